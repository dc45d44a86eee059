"""The node's parameters: descriptors from the settings table, start-up values checked by
name, the parameter-file checks rcl does not make.
"""

from __future__ import annotations

import re

import yaml
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..config import (
    PIPELINE_SETTINGS,
    SETTINGS,
    SETTINGS_BY_NAME,
    check_value,
    flattened,
    pipeline_config,
    unknown_names,
    unknown_node_parameters,
)
from ..image_codec import short_repr

PIPELINE_NAMES = frozenset(s.name for s in PIPELINE_SETTINGS)


def declare_settings(node: Node) -> frozenset[str]:
    """Declare every setting as a parameter of ``node``, with its descriptor (type, range,
    choices in the description, read-only), after checking the start-up overrides (-p,
    --params-file): an unknown name raises ValueError naming the closest known ones, a value of
    the wrong type or out of range ParameterException. Returns the overrides' names.
    """
    overrides = start_up_overrides(node)
    unknown = unknown_node_parameters(overrides)
    if unknown:
        plural = "s" if len(unknown) > 1 else ""
        raise ValueError(
            f"unknown parameter{plural} {unknown_names(unknown, [s.name for s in SETTINGS])}"
        )
    node.add_pre_set_parameters_callback(integers_as_doubles)
    for s in SETTINGS:
        value_range = None if s.low is None else (s.low, s.high)
        choices = f" (one of: {', '.join(s.choices)})" if s.choices else ""
        override = overrides.get(s.name)
        if override is not None:
            overrides[s.name] = checked_override(s, override)
        node.declare_parameter(
            s.name,
            s.default,
            descriptor(s.name, s.default, s.description + choices, value_range, s.read_only),
        )
    return frozenset(overrides)


def pipeline_values(node: Node, changes: dict | None = None) -> dict:
    """The node's pipeline settings by name, with ``changes`` applied (not set)."""
    values = {name: node.get_parameter(name).value for name in PIPELINE_NAMES}
    values.update(changes or {})
    if "attributes.names" in values:
        values["attributes.names"] = list(values["attributes.names"])
    return values


def validated_change(node: Node, parameters: list[Parameter]) -> SetParametersResult:
    """An on-set callback's answer: refused, with the reason, if the change gives no valid
    pipeline config.
    """
    changes = {p.name: p.value for p in parameters if p.name in PIPELINE_NAMES}
    try:
        pipeline_config(pipeline_values(node, changes))
        for p in parameters:
            if p.name in SETTINGS_BY_NAME and p.name not in PIPELINE_NAMES:
                check_value(SETTINGS_BY_NAME[p.name], p.value)
    except ValueError as error:
        return SetParametersResult(successful=False, reason=str(error))
    return SetParametersResult(successful=True)


def descriptor(name, default, description, value_range, read_only):
    """The ParameterDescriptor of a setting: its type from ``default``, its range, its text."""
    descriptor = ParameterDescriptor(name=name, description=description, read_only=read_only)
    if isinstance(default, bool):
        descriptor.type = ParameterType.PARAMETER_BOOL
    elif isinstance(default, int):
        descriptor.type = ParameterType.PARAMETER_INTEGER
        if value_range is not None:
            descriptor.integer_range = [
                IntegerRange(from_value=int(value_range[0]), to_value=int(value_range[1]), step=1)
            ]
    elif isinstance(default, float):
        descriptor.type = ParameterType.PARAMETER_DOUBLE
        if value_range is not None:
            descriptor.floating_point_range = [
                FloatingPointRange(
                    from_value=float(value_range[0]), to_value=float(value_range[1]), step=0.0
                )
            ]
    elif isinstance(default, list):
        descriptor.type = ParameterType.PARAMETER_STRING_ARRAY
    else:
        descriptor.type = ParameterType.PARAMETER_STRING
    return descriptor


def is_double_setting(name: str) -> bool:
    """Whether the setting ``name`` holds a float (so an integer given for it is converted)."""
    setting = SETTINGS_BY_NAME.get(name)
    return setting is not None and type(setting.default) is float


def integers_as_doubles(parameters: list[Parameter]) -> list[Parameter]:
    """Pre-set callback: ``ros2 param set /dac_node dac.alpha_initial 1`` sends an integer;
    a double setting takes it as 1.0, as users expect, instead of a type error.
    """
    return [
        Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
        if p.type_ == Parameter.Type.INTEGER and is_double_setting(p.name)
        else p
        for p in parameters
    ]


def checked_override(setting, override: Parameter) -> Parameter:
    """A start-up value (``-p``, ``--params-file``) of ``setting``: an integer for a double
    becomes a double; any other type mismatch raises ValueError naming the parameter (rclpy
    would raise a type exception whose message names neither the value nor the type wanted).
    """
    value = override.value
    wanted = type(setting.default)
    if wanted is float and type(value) is int:
        return Parameter(setting.name, Parameter.Type.DOUBLE, float(value))
    fits = type(value) is wanted or (wanted is list and isinstance(value, (list, tuple)))
    if not fits:
        kind = {
            bool: "true or false",
            int: "an integer",
            float: "a number",
            str: "a string",
            list: "a list of strings",
        }[wanted]
        raise ValueError(f"{setting.name} must be {kind}, got {short_repr(value)}")
    return override


#: The rclpy releases whose ``Node._parameter_overrides`` holds the start-up values.
RCLPY_CHECKED = "9.1 (Kilted)"


def start_up_overrides(node: Node) -> dict:
    """The node's start-up parameter values (``-p``, ``--params-file``; name -> Parameter),
    before they are declared. rclpy has no public API for them (the node checks and converts
    them before declaring, so a wrong type is refused by name); if the attribute moves this
    raises RuntimeError instead of silently skipping those checks.
    """
    overrides = getattr(node, "_parameter_overrides", None)
    if not isinstance(overrides, dict):
        from importlib.metadata import version

        raise RuntimeError(
            f"rclpy {version('ros-rclpy')} no longer keeps the start-up "
            "parameters as Node._parameter_overrides (checked with rclpy "
            f"{RCLPY_CHECKED}); dac_node needs updating for it"
        )
    return overrides


class UnknownParameter(ParameterNotDeclaredException):
    """ParameterNotDeclaredException with a message of ours (the services send ``str()``)."""

    def __init__(self, text: str):
        super().__init__([])
        self.text = text

    def __str__(self) -> str:
        return self.text


def params_files(argv) -> list[str]:
    """The ``--params-file`` paths among the ROS arguments of ``argv``."""
    files, ros = [], False
    for k, arg in enumerate(argv):
        if arg == "--ros-args":
            ros = True
        elif arg == "--":
            ros = False
        elif ros and arg == "--params-file" and k + 1 < len(argv):
            files.append(argv[k + 1])
    return files


def check_params_file_applies(path: str, node_name: str, given=()) -> None:
    """Raise ``ValueError`` when no section of the parameter file applies to ``node_name``
    (its fully qualified name) and none of its parameters reached the node (``given``: the
    names the node received): a file keyed ``dac:`` would otherwise be ignored silently.
    Sections are matched as rcl matches them: ``/**`` any namespaces, ``*`` one name.
    """
    with open(path) as stream:
        sections = yaml.safe_load(stream) or {}
    if not isinstance(sections, dict):
        return  # rcl has parsed it already; nothing to say here
    for section in sections.values():
        values = section.get("ros__parameters") if isinstance(section, dict) else None
        if isinstance(values, dict) and set(flattened(values)) & set(given):
            return
    if any(section_applies(key, node_name) for key in sections):
        return
    raise ValueError(
        f"parameter file {path} has no section for {node_name} (its sections: "
        f"{', '.join(map(str, sections))}); key it '/**:' or "
        f"'{node_name}:'"
    )


def section_applies(key, node_name: str) -> bool:
    """Whether a parameter file's section ``key`` applies to the node ``node_name`` (fully
    qualified), as rcl matches them: ``/**`` any namespaces, ``*`` one name.
    """
    pattern = "/" + str(key).lstrip("/")
    regex = re.escape(pattern).replace(r"/\*\*", "(/[^/]+)*").replace(r"\*", "[^/]*")
    return re.fullmatch(regex, node_name) is not None
