"""``dac_param``: a running node's parameters without the ``ros2`` CLI, as ``ros2 param`` has
them.

The pip path has no ``ros2 param``; this is the same thing for one node, over the standard
parameter services (``rclpy.parameter_client.AsyncParameterClient``)::

    dac_param list                                   # every parameter of /dac_node
    dac_param get susan.max_features dac.max_epochs
    dac_param set susan.max_features 300 time_budget 0.5   # all or none
    dac_param describe susan.max_features            # type, range, read-only, meaning
    dac_param dump > params.yaml                     # a file --params-file accepts
    dac_param load params.yaml                       # all or none
    dac_param --node /cam/dac_node get time_budget   # another name or namespace
    dac_param list --ros-args -r __ns:=/x            # ROS arguments after --ros-args

``--node`` is resolved as ``ros2 param`` resolves it: a relative name (the default,
``dac_node``) in the namespace given by ``-r __ns:=``, else in ``/``. Values are read as YAML,
as ``ros2 param set`` reads them (``300`` an integer, ``0.5`` a double, ``true`` a bool,
``[x, y]`` a list), and checked against the parameter's type before anything is sent (an
integer is taken for a double, any text for a string). ``set`` and ``load`` are atomic: the
node takes every value or none. Exit codes: 0 done; 1 the node refused (its reason is
printed, nothing was set); 2 bad arguments, a value of the wrong type, a name the node does
not have (with the closest one), or no node answering under that name (the nodes that do
answer are listed).
"""

from __future__ import annotations

import argparse
import sys

import yaml

#: What a parameter of each ``rcl_interfaces/msg/ParameterType`` holds, for messages.
TYPE_NAMES = {
    0: "not set",
    1: "a bool",
    2: "an integer",
    3: "a double",
    4: "a string",
    5: "a byte array",
    6: "a list of bools",
    7: "a list of integers",
    8: "a list of doubles",
    9: "a list of strings",
}

COMMANDS = ("list", "get", "set", "describe", "dump", "load")


class ParamError(Exception):
    """A user-facing problem: bad arguments, a wrong type, an unknown name (exit code 2)."""


def _arguments(argv):
    """The parsed arguments and the rest (``--ros-args`` ...); exits 2 on bad ones."""
    parser = argparse.ArgumentParser(
        prog="dac_param",
        description=(
            "List, get, set, describe, dump or load the parameters of a running dac_node "
            "(no ros2 CLI needed)."
        ),
    )
    parser.add_argument(
        "--node",
        default="dac_node",
        help="node name, relative ones in the --ros-args namespace (default dac_node)",
    )
    parser.add_argument(
        "--timeout", type=float, default=5.0, help="seconds to wait for the node (default 5)"
    )
    parser.add_argument("command", choices=COMMANDS)
    parser.add_argument(
        "arguments",
        nargs="*",
        help="get, describe: NAME...; set: NAME VALUE ...; load: FILE",
    )
    args, ros_args = parser.parse_known_args(argv)
    if args.command in ("get", "describe") and not args.arguments:
        parser.error(f"{args.command} needs one or more parameter names")
    if args.command == "set" and (not args.arguments or len(args.arguments) % 2):
        parser.error("set needs NAME VALUE pairs")
    if args.command in ("list", "dump") and args.arguments:
        parser.error(f"{args.command} takes no names")
    if args.command == "load" and len(args.arguments) != 1:
        parser.error("load needs one parameter file")
    return args, ros_args


def node_name_in(namespace: str, name: str) -> str:
    """``name`` made absolute as ``ros2 param`` does: a relative one in ``namespace``."""
    if name.startswith("/"):
        return name
    return f"{namespace.rstrip('/')}/{name}"


def described_value(value) -> str:
    """``value`` (as read from YAML) in words: "the string 'abc'", "the integer 3"."""
    kind = {bool: "bool", int: "integer", float: "double", str: "string", list: "list"}.get(
        type(value), type(value).__name__
    )
    return f"the {kind} {value!r}" if kind == "string" else f"the {kind} {value}"


def typed_parameter(name: str, text: str, wanted: int):
    """The ``rclpy.parameter.Parameter`` of ``text`` (read as YAML; any text for a string)
    for a parameter of type ``wanted``; ParamError as :func:`checked_parameter`.
    """
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ParamError(f"{name}: cannot read {text!r} as a value: {error}") from None
    from rclpy.parameter import Parameter

    if wanted == Parameter.Type.STRING.value and not isinstance(value, str):
        value = text
    return checked_parameter(name, value, wanted)


def checked_parameter(name: str, value, wanted: int):
    """The ``rclpy.parameter.Parameter`` of ``value`` for a parameter of type ``wanted``, an
    integer taken for a double (as the node takes it). Raises ParamError naming the type
    wanted and the value given.
    """
    from rclpy.parameter import Parameter

    if wanted == Parameter.Type.DOUBLE.value and type(value) is int:
        value = float(value)
    try:
        parameter = Parameter(name, value=value)
    except TypeError:
        parameter = None
    if parameter is None or (wanted != 0 and parameter.type_.value != wanted):
        raise ParamError(
            f"{name}: expected {TYPE_NAMES.get(wanted, wanted)}, got {described_value(value)}"
        )
    return parameter


def nested(values: dict) -> dict:
    """Dotted names -> values as the nested mapping of a ``ros__parameters`` section."""
    tree: dict = {}
    for name, value in sorted(values.items()):
        *path, leaf = name.split(".")
        branch = tree
        for key in path:
            branch = branch.setdefault(key, {})
        branch[leaf] = value
    return tree


def file_values(path: str, node_name: str) -> dict:
    """The parameters a ``--params-file`` gives ``node_name``: every section that applies
    (``/**``, the node's name, wildcards), later ones winning. Raises ParamError for a file
    that cannot be read or has no section for the node.
    """
    from .config import flattened
    from .node.parameters import section_applies

    try:
        with open(path) as stream:
            sections = yaml.safe_load(stream) or {}
    except (OSError, yaml.YAMLError) as error:
        raise ParamError(f"cannot read the parameter file {path}: {error}") from None
    if not isinstance(sections, dict):
        raise ParamError(f"parameter file {path} is not a mapping of node sections")
    values: dict = {}
    applied = False
    for key, section in sections.items():
        if not section_applies(key, node_name):
            continue
        parameters = section.get("ros__parameters") if isinstance(section, dict) else None
        if not isinstance(parameters, dict):
            raise ParamError(f"section {key!r} of {path} has no ros__parameters mapping")
        applied = True
        values.update(flattened(parameters))
    if not applied:
        raise ParamError(
            f"parameter file {path} has no section for {node_name} (its sections: "
            f"{', '.join(map(str, sections)) or 'none'})"
        )
    return values


class NodeParameters:
    """The parameter services of one running node, waited on with a timeout."""

    def __init__(self, node, name: str, timeout: float):
        from rclpy.parameter_client import AsyncParameterClient

        self.node, self.name, self.timeout = node, name, timeout
        self.client = AsyncParameterClient(node, name)

    def wait(self, future):
        """The future's result, spun for; TimeoutError after ``timeout`` s."""
        import rclpy

        rclpy.spin_until_future_complete(self.node, future, timeout_sec=self.timeout)
        if not future.done():
            raise TimeoutError(f"{self.name} did not answer within {self.timeout:g} s")
        return future.result()

    def names(self) -> list[str]:
        """Every parameter name of the node, sorted."""
        return sorted(self.wait(self.client.list_parameters()).result.names)

    def values(self, names: list[str]) -> dict:
        """Name -> Python value (None: not set)."""
        from rclpy.parameter import parameter_value_to_python

        answer = self.wait(self.client.get_parameters(names)).values
        return {n: parameter_value_to_python(v) for n, v in zip(names, answer, strict=True)}

    def descriptors(self, names: list[str]) -> dict:
        """Name -> ``rcl_interfaces/msg/ParameterDescriptor``."""
        answer = self.wait(self.client.describe_parameters(names)).descriptors
        return dict(zip(names, answer, strict=True))

    def set_atomically(self, parameters) -> tuple[bool, str]:
        """Set all of ``parameters`` or none: (done, the node's reason if not)."""
        result = self.wait(self.client.set_parameters_atomically(parameters)).result
        return result.successful, result.reason

    def check_known(self, asked) -> list[str]:
        """The node's names; ParamError naming an unknown one of ``asked`` (and the closest)."""
        names = self.names()
        unknown = [name for name in asked if name not in names]
        if unknown:  # rclpy itself would answer "undeclared parameter(s): []"
            from .config import unknown_names

            raise ParamError(f"{self.name} has no parameter {unknown_names(unknown, names)}")
        return names


def parameter_nodes(node) -> list[str]:
    """The nodes that offer parameter services now (``dac_param`` itself offers none)."""
    suffix = "/set_parameters"
    return sorted(
        name.removesuffix(suffix)
        for name, types in node.get_service_names_and_types()
        if name.endswith(suffix) and "rcl_interfaces/srv/SetParameters" in types
    )


def describe(descriptor) -> str:
    """A parameter's descriptor as ``ros2 param describe`` shows it."""
    lines = [
        f"Parameter name: {descriptor.name}",
        f"  Type: {TYPE_NAMES.get(descriptor.type, descriptor.type)}",
    ]
    if descriptor.description:
        lines.append(f"  Description: {descriptor.description}")
    for interval in (*descriptor.integer_range, *descriptor.floating_point_range):
        lines.append(f"  Range: {interval.from_value:g} to {interval.to_value:g}")
    if descriptor.additional_constraints:
        lines.append(f"  Constraints: {descriptor.additional_constraints}")
    lines.append(f"  Read only: {'yes' if descriptor.read_only else 'no'}")
    return "\n".join(lines)


def _set_or_say(target: NodeParameters, parameters, nothing: str) -> bool:
    """Set all of ``parameters`` or none; False, with the node's reason on stderr ("nothing
    ``nothing``: ..."), when it refused.
    """
    done, reason = target.set_atomically(parameters)
    if not done:
        print(
            f"dac_param: nothing {nothing}: {target.name} refused: {reason or 'no reason given'}",
            file=sys.stderr,
        )
    return done


def _set(target: NodeParameters, arguments: list[str]) -> int:
    """Set NAME VALUE pairs atomically (values read as YAML, checked against their types)."""
    pairs = list(zip(arguments[::2], arguments[1::2], strict=True))
    target.check_known([name for name, _ in pairs])
    descriptors = target.descriptors([name for name, _ in pairs])
    parameters = [typed_parameter(name, text, descriptors[name].type) for name, text in pairs]
    if not _set_or_say(target, parameters, "set"):
        return 1
    for name, text in pairs:
        print(f"{name}: set to {text}")
    return 0


def _load(target: NodeParameters, path: str) -> int:
    """Set a parameter file's values atomically; read-only ones it gives at their current
    value (a ``dump`` loaded back) are left out, others are the node's to refuse.
    """
    wanted = file_values(path, target.name)
    target.check_known(wanted)
    current = target.values(list(wanted))
    descriptors = target.descriptors(list(wanted))
    parameters, unchanged = [], 0
    for name, value in wanted.items():
        if descriptors[name].read_only and current[name] == value:
            unchanged += 1
            continue
        parameters.append(checked_parameter(name, value, descriptors[name].type))
    if parameters and not _set_or_say(target, parameters, "loaded"):
        return 1
    kept = f" ({unchanged} read-only at their value left as they are)" if unchanged else ""
    print(f"dac_param: loaded {len(parameters)} parameters from {path} into {target.name}{kept}")
    return 0


def _run(args, target: NodeParameters) -> int:
    if args.command == "list":
        print("\n".join(target.names()))
        return 0
    if args.command == "set":
        return _set(target, args.arguments)
    if args.command == "load":
        return _load(target, args.arguments[0])
    if args.command == "dump":
        values = target.values(target.names())
        section = {target.name: {"ros__parameters": nested(values)}}
        print(yaml.safe_dump(section, sort_keys=True, default_flow_style=None), end="")
        return 0
    target.check_known(args.arguments)
    if args.command == "describe":
        descriptors = target.descriptors(args.arguments)
        print("\n".join(describe(descriptors[name]) for name in args.arguments))
        return 0
    for name, value in target.values(args.arguments).items():
        print(f"{name}: {'(not set)' if value is None else value}")
    return 0


def main(argv=None) -> int:
    """``dac_param``: see the module docstring."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    args, ros_args = _arguments(argv)
    rclpy.init(args=[sys.argv[0], *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("dac_param", start_parameter_services=False)
    name = node_name_in(node.get_namespace(), args.node)
    try:
        target = NodeParameters(node, name, args.timeout)
        if not target.client.wait_for_services(timeout_sec=args.timeout):
            others = parameter_nodes(node)
            print(
                f"dac_param: error: no node {name} answers parameter requests after "
                f"{args.timeout:g} s; nodes that do: {', '.join(others) or 'none'} "
                "(--node NAME; is it running, on this ROS_DOMAIN_ID?)",
                file=sys.stderr,
            )
            return 2
        return _run(args, target)
    except (ParamError, TimeoutError) as error:
        print(f"dac_param: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
