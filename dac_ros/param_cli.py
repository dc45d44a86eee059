"""``dac_param``: list, get and set a running node's parameters without the ``ros2`` CLI.

The pip path has no ``ros2 param``; this is the same thing for one node, over the standard
parameter services (``rclpy.parameter_client.AsyncParameterClient``)::

    dac_param list                                   # every parameter of /dac_node
    dac_param get susan.max_features dac.max_epochs
    dac_param set susan.max_features 300 time_budget 0.5
    dac_param --node /cam/dac_node get time_budget   # another name or namespace
    dac_param list --ros-args -r __ns:=/x            # ROS arguments after --ros-args

Values are read as YAML, as ``ros2 param set`` reads them (``300`` an integer, ``0.5`` a
double, ``true`` a bool, ``[x, y]`` a list). Exit codes: 0 done; 1 the node refused a value
(its reason is printed); 2 bad arguments, a name the node does not have (with the closest
one), or no node answering under that name.
"""

from __future__ import annotations

import argparse
import sys

import yaml


def _arguments(argv):
    """The parsed arguments and the rest (``--ros-args`` ...); exits 2 on bad ones."""
    parser = argparse.ArgumentParser(
        prog="dac_param",
        description=("List, get or set the parameters of a running dac_node (no ros2 CLI needed)."),
    )
    parser.add_argument("--node", default="/dac_node", help="node name (default /dac_node)")
    parser.add_argument(
        "--timeout", type=float, default=5.0, help="seconds to wait for the node (default 5)"
    )
    parser.add_argument("command", choices=("list", "get", "set"))
    parser.add_argument("arguments", nargs="*", help="get: NAME...; set: NAME VALUE ...")
    args, ros_args = parser.parse_known_args(argv)
    if args.command == "get" and not args.arguments:
        parser.error("get needs one or more parameter names")
    if args.command == "set" and (not args.arguments or len(args.arguments) % 2):
        parser.error("set needs NAME VALUE pairs")
    if args.command == "list" and args.arguments:
        parser.error("list takes no names")
    return args, ros_args


def _set(client, wait, arguments: list[str]) -> int:
    """Set NAME VALUE pairs (values read as YAML); 1 if the node refused any, with its reason."""
    from rclpy.parameter import Parameter

    pairs = list(zip(arguments[::2], arguments[1::2], strict=True))
    try:
        parameters = [Parameter(name, value=yaml.safe_load(text)) for name, text in pairs]
    except (yaml.YAMLError, TypeError) as error:
        print(f"dac_param: error: cannot read a value: {error}", file=sys.stderr)
        return 2
    results = wait(client.set_parameters(parameters)).results
    refused = 0
    for (name, text), result in zip(pairs, results, strict=True):
        if result.successful:
            print(f"{name}: set to {text}")
        else:
            refused += 1
            print(
                f"dac_param: {name} refused: {result.reason or 'no reason given'}",
                file=sys.stderr,
            )
    return 1 if refused else 0


def main(argv=None) -> int:
    """``dac_param``: see the module docstring."""
    import rclpy
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.signals import SignalHandlerOptions

    args, ros_args = _arguments(argv)
    rclpy.init(args=[sys.argv[0], *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("dac_param", start_parameter_services=False)
    try:
        client = AsyncParameterClient(node, args.node)
        if not client.wait_for_services(timeout_sec=args.timeout):
            print(
                f"dac_param: error: no node {args.node} answers parameter requests after "
                f"{args.timeout:g} s (is it running, on this ROS_DOMAIN_ID, under that name?"
                " --node /namespace/name)",
                file=sys.stderr,
            )
            return 2

        def wait(future):
            rclpy.spin_until_future_complete(node, future, timeout_sec=args.timeout)
            if not future.done():
                raise TimeoutError(f"{args.node} did not answer within {args.timeout:g} s")
            return future.result()

        names = sorted(wait(client.list_parameters()).result.names)
        if args.command == "list":
            print("\n".join(names))
            return 0
        asked = args.arguments if args.command == "get" else args.arguments[::2]
        unknown = [name for name in asked if name not in names]
        if unknown:  # rclpy itself would answer "undeclared parameter(s): []"
            from .config import unknown_names

            print(
                f"dac_param: error: {args.node} has no parameter {unknown_names(unknown, names)}",
                file=sys.stderr,
            )
            return 2
        if args.command == "get":
            values = wait(client.get_parameters(args.arguments)).values
            for name, value in zip(args.arguments, values, strict=True):
                shown = parameter_value_to_python(value)
                print(f"{name}: {'(not set)' if shown is None else shown}")
            return 0
        return _set(client, wait, args.arguments)
    except TimeoutError as error:
        print(f"dac_param: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
