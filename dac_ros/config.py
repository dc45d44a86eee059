"""Settings into configs: :func:`pipeline_config` builds the core's frozen configs from flat
settings (the table is :mod:`dac_ros.settings`, re-exported here), checked by name, type and
range; the parameter files (YAML) are read here, and ``config/dac.yaml`` is generated from
the table (:func:`parameter_file_text`, ``python -m dac_ros.config``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from dataclasses import fields as dataclass_fields
from functools import cached_property
from pathlib import Path
from typing import Any, TypeVar

from . import susan, visibility
from .attributes import AttributeConfig
from .dac import DacConfig
from .detector import Detector, detector_for
from .image_codec import DecodeConfig
from .prior import PriorConfig
from .settings import (
    NODE_SETTINGS,
    PIPELINE_SETTINGS,
    ROS_PARAMETER_NAMES,
    SETTINGS,
    SETTINGS_BY_NAME,
    Setting,
)
from .tuning import ParallaxConfig, RescueConfig

__all__ = [
    "NODE_SETTINGS",
    "PIPELINE_SETTINGS",
    "ROS_PARAMETER_NAMES",
    "SETTINGS",
    "SETTINGS_BY_NAME",
    "PipelineConfig",
    "Setting",
    "check_value",
    "flattened",
    "imu_settings_from_file",
    "load_yaml_settings",
    "parameter_file_text",
    "parameter_reference_markdown",
    "parameter_summary_markdown",
    "pipeline_config",
    "settings_from_file",
]


@dataclass(frozen=True)
class PipelineConfig:
    """Everything the frame-to-frame matcher needs, validated: one frozen config per stage."""

    susan: susan.SusanConfig = field(default_factory=susan.SusanConfig)
    attributes: AttributeConfig = field(default_factory=AttributeConfig)
    dac: DacConfig = field(default_factory=DacConfig)
    decode: DecodeConfig = field(default_factory=DecodeConfig)
    prior: PriorConfig = field(default_factory=PriorConfig)
    max_time_gap: float = 0.0
    rescue_alignment: bool = True
    refine_model: str = "none"
    refine_threshold: float = 3.0
    coherence_px: float = 4.0  # refine.coherence_px (0: off)
    edge_asymmetry: float = 0.3  # refine.edge_asymmetry (0: off)
    visible_ncc: float = visibility.VISIBLE_NCC  # occlusion.visible_ncc
    detector_name: str = "susan"  # a key of dac_ros.detector.DETECTORS
    rescue: RescueConfig = field(default_factory=RescueConfig)
    parallax: ParallaxConfig = field(default_factory=ParallaxConfig)

    def __post_init__(self) -> None:
        self.detector  # noqa: B018 -- an unknown name or settings it cannot take fail here

    @cached_property
    def detector(self) -> Detector:
        """The frame detector: ``detector_name``'s with the SUSAN settings ``susan``."""
        return detector_for(self.detector_name, self.susan)


def check_value(setting: Setting, value: Any) -> Any:
    """``value`` as ``setting`` takes it (an int for a double becomes a float); raises
    ValueError naming the setting when it is of the wrong type, outside the range or not one
    of the choices.
    """
    if setting.choices is not None:
        if value not in setting.choices:
            raise ValueError(f"{setting.name}={value!r} is not one of {list(setting.choices)}")
        return value
    if isinstance(setting.default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{setting.name} must be true or false, got {value!r}")
        return value
    if isinstance(setting.default, list):
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise ValueError(f"{setting.name} must be a list of names, got {value!r}")
        return list(value)
    if isinstance(setting.default, str):
        if not isinstance(value, str) or not value.strip():
            raise ValueError(f"{setting.name} must be a non-empty string, got {value!r}")
        return value
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise ValueError(f"{setting.name} must be a number, got {value!r}")
    if isinstance(setting.default, int) and int(value) != value:
        raise ValueError(f"{setting.name} must be an integer, got {value!r}")
    if (setting.low is not None and value < setting.low) or (
        setting.high is not None and value > setting.high
    ):
        raise ValueError(f"{setting.name}={value!r} is outside [{setting.low}, {setting.high}]")
    if setting.off_or_at_least is not None and 0 < value < setting.off_or_at_least:
        raise ValueError(
            f"{setting.name}={value!r} must be 0 (off) or at least {setting.off_or_at_least:g}"
        )
    return type(setting.default)(value)


def pipeline_config(values: Mapping[str, Any] | None = None) -> PipelineConfig:
    """Build a :class:`PipelineConfig` from flat settings (missing ones take their defaults).

    Raises ``ValueError`` naming the setting for unknown names, wrong types, values outside
    their range, and combinations that do not fit (e.g. ``nms_size`` 6).
    """
    values = dict(values or {})
    unknown = sorted(set(values) - {s.name for s in PIPELINE_SETTINGS})
    if unknown:
        plural = "s" if len(unknown) > 1 else ""
        raise ValueError(
            f"unknown setting{plural} {unknown_names(unknown, [s.name for s in PIPELINE_SETTINGS])}"
        )
    v = {
        s.name: check_value(s, values[s.name]) if s.name in values else s.default
        for s in PIPELINE_SETTINGS
    }
    if v["image.bit_depth"] not in (0, *range(8, 17)):
        raise ValueError(
            f"image.bit_depth must be 0 (from each frame) or 8 to 16, got {v['image.bit_depth']!r}"
        )
    if v["susan.nms_size"] not in (5, 7):
        raise ValueError(f"susan.nms_size must be 5 or 7, got {v['susan.nms_size']!r}")
    detector = _detector(v)
    attributes = _attributes(v)
    dac = _dac(v, attributes)
    motion_prior = _prior(v)
    return PipelineConfig(
        susan=detector,
        attributes=attributes,
        dac=dac,
        prior=motion_prior,
        decode=DecodeConfig(
            bit_depth=v["image.bit_depth"] or None, max_pixels=v["image.max_pixels"]
        ),
        max_time_gap=v["pipeline.max_time_gap"],
        rescue_alignment=v["pipeline.rescue_alignment"],
        refine_model=v["refine.model"],
        refine_threshold=v["refine.threshold"],
        coherence_px=v["refine.coherence_px"],
        edge_asymmetry=v["refine.edge_asymmetry"],
        visible_ncc=v["occlusion.visible_ncc"],
        detector_name=v["detector"],
        rescue=_grouped(RescueConfig, "rescue", v),
        parallax=_grouped(ParallaxConfig, "parallax", v),
    )


_Grouped = TypeVar("_Grouped", RescueConfig, ParallaxConfig)


def _grouped(config_class: type[_Grouped], group: str, v: dict[str, Any]) -> _Grouped:
    """``config_class`` from the checked settings ``v`` named ``group.<field>``."""
    try:
        return config_class(
            **{f.name: v[f"{group}.{f.name}"] for f in dataclass_fields(config_class)}
        )
    except ValueError as error:
        raise ValueError(f"{group}: {error}") from None


def _detector(v: dict[str, Any]) -> susan.SusanConfig:
    """The SUSAN stage's config from the checked settings ``v``."""
    return susan.SusanConfig(
        t=v["susan.brightness_threshold"],
        mode=v["susan.mode"],
        nms=v["susan.nms_size"],
        max_features=v["susan.max_features"],
        min_distance=v["susan.min_distance"],
        presmooth=v["susan.presmooth"],
        auto_threshold=v["susan.auto_threshold"],
        subpixel=v["susan.subpixel"],
        fill_steps=v["susan.fill_steps"],
        fill_factor=v["susan.fill_factor"],
        g=v["susan.geometric_threshold"] or None,
    )


def _attributes(v: dict[str, Any]) -> AttributeConfig:
    """The attribute stage's config from the checked settings ``v``."""
    try:
        return AttributeConfig(
            names=tuple(v["attributes.names"]),
            coordinate_weight=v["attributes.coordinate_weight"],
            coordinate_scale=v["attributes.coordinate_scale"],
            sigma=v["attributes.sigma"],
            patch_radius=v["attributes.patch_radius"],
            patch_step=v["attributes.patch_step"],
        )
    except ValueError as error:
        raise ValueError(f"attributes: {error}") from None


def _dac(v: dict[str, Any], attributes: AttributeConfig) -> DacConfig:
    """DAC's config from the checked settings ``v``: the neighbourhood moves the coordinate
    columns of ``attributes`` (``dac.neighbours_move: coordinates``).
    """
    spatial = None
    if v["dac.neighbours_move"] == "coordinates":
        columns = attributes.column_names()
        spatial = tuple(columns.index(c) for c in ("x", "y") if c in columns) or None
    delta = None
    if v["dac.delta_initial"] > 0:
        delta = (v["dac.delta_initial"], v["dac.delta_final"] or v["dac.delta_initial"])
    try:
        return DacConfig(
            alpha=(v["dac.alpha_initial"], v["dac.alpha_final"]),
            rho=(v["dac.rho_initial"], v["dac.rho_final"]),
            delta=delta,
            max_epochs=v["dac.max_epochs"],
            delta_factor=v["dac.delta_factor"],
            seed=v["seed"],
            stop_when_stalled=v["dac.stop_when_stalled"],
            spatial_columns=spatial,
        )
    except ValueError as error:
        raise ValueError(f"dac: {error}") from None


def _prior(v: dict[str, Any]) -> PriorConfig:
    """The motion prior's config from the checked settings ``v``."""
    try:
        return PriorConfig(
            **{
                name: v[f"prior.{name}"]
                for name in (
                    "mode",
                    "coarse_level",
                    "coarse_features",
                    "min_support",
                    "min_inlier_ratio",
                    "min_support_kept",
                    "fit_threshold",
                    "rho_per_px",
                    "rho_final",
                    "delta_photometric",
                    "epochs_at_floor",
                    "aligned_delta_photometric",
                    "aligned_epochs",
                    "gyro_uncertainty",
                    "parallax",
                    "cold_delta_final",
                )
            }
        )
    except ValueError as error:
        raise ValueError(f"prior: {error}") from None


def flattened(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested ``ros__parameters`` mapping as dotted names -> values."""
    flat = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flattened(value, name + "."))
        else:
            flat[name] = value
    return flat


def load_yaml_settings(path: str | Path, node_name: str = "dac_node") -> dict[str, Any]:
    """Flat settings from a ROS 2 parameter file (``<node>: ros__parameters: ...``).

    Parameters
    ----------
    path : str or Path
    node_name : str
        The section to read; ``/<node_name>`` and the ``/**`` wildcard are accepted too.

    Returns
    -------
    dict
        ``{"susan.max_features": 500, ...}``: nested keys joined with dots, values as in
        the file (not validated: see :func:`pipeline_config`).

    Raises
    ------
    ValueError
        A missing file, YAML that does not parse, or no ``ros__parameters`` section.
    """
    import yaml

    path = Path(path)
    try:
        tree = yaml.safe_load(path.read_text())
    except OSError as error:
        raise ValueError(f"cannot read parameter file {path}: {error.strerror}") from None
    except yaml.YAMLError as error:
        raise ValueError(f"parameter file {path} is not valid YAML: {error}") from None
    for section in (node_name, f"/{node_name}", "/**"):
        if (
            isinstance(tree, Mapping)
            and isinstance(tree.get(section), Mapping)
            and "ros__parameters" in tree[section]
        ):
            return flattened(tree[section]["ros__parameters"] or {})
    raise ValueError(f"parameter file {path} has no '{node_name}: ros__parameters:' section")


def unknown_names(unknown: Sequence[str], known: Sequence[str]) -> str:
    """``'a' (did you mean 'b'?), 'c'``: the unknown names, each with the closest known one."""
    import difflib

    hints = []
    for name in unknown:
        close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
        hints.append(f"{name!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
    return ", ".join(hints)


def unknown_node_parameters(names: Iterable[str]) -> list[str]:
    """Those of ``names`` (parameter names given to the node) that are no setting of
    :data:`SETTINGS`, no ROS parameter (``use_sim_time``, ...) and no ``qos_overrides.*``.
    """
    known = {s.name for s in SETTINGS} | set(ROS_PARAMETER_NAMES)
    return sorted(n for n in names if n not in known and not n.startswith("qos_overrides."))


def settings_from_file(path: str | Path | None) -> dict[str, Any]:
    """Pipeline settings from a ROS 2 parameter file, for the tools without a node.

    The node's own settings, ``use_sim_time`` and ``qos_overrides.*`` are accepted and left
    out; any other name raises ``ValueError`` with the closest valid name (a typo must not
    silently leave a default in place). None gives ``{}``.
    """
    if path is None:
        return {}
    flat = load_yaml_settings(path)
    pipeline = {s.name for s in PIPELINE_SETTINGS}
    unknown = unknown_node_parameters(flat)
    if unknown:
        plural = "s" if len(unknown) > 1 else ""
        raise ValueError(
            f"parameter file {path}: unknown parameter{plural} "
            f"{unknown_names(unknown, [s.name for s in SETTINGS])}"
        )
    return {k: v for k, v in flat.items() if k in pipeline}


def imu_settings_from_file(path: str | Path | None) -> dict[str, Any]:
    """The ``imu.*`` settings of a ROS 2 parameter file (``dac_bag --imu-topic`` reads the
    IMU's calibration from the node's file); ``{}`` for None.
    """
    if path is None:
        return {}
    return {k: v for k, v in load_yaml_settings(path).items() if k.startswith("imu.")}


def parameter_file_text() -> str:
    """``config/dac.yaml``: every setting of :data:`SETTINGS` with its description and
    default, under ``/**:`` so that a renamed node reads it too. The shipped file is this
    text (a test checks it); regenerate it with ``python -m dac_ros.config``.
    """
    import json

    lines = [
        "# Defaults of dac_node (and of dac_match / dac_bag, which read the same file).",
        "# Generated from dac_ros/config.py: python -m dac_ros.config > config/dac.yaml",
        "# Use: ros2 run dac_ros dac_node --ros-args --params-file config/dac.yaml",
        "#  or: dac_node --ros-args --params-file config/dac.yaml -p susan.max_features:=300",
        "# Read-only settings (attributes.names, image_transport) can only be set at start-up.",
        "/**:",
        "  ros__parameters:",
    ]
    group = None
    for setting in SETTINGS:
        prefix, _, key = setting.name.rpartition(".")
        if prefix != group:
            group = prefix
            if prefix:
                lines.append(f"    {prefix}:")
        indent = "      " if prefix else "    "
        lines.append(f"{indent}# {setting.description}")
        value = json.dumps(setting.default)  # JSON scalars and lists are YAML
        if isinstance(setting.default, float):
            value = repr(setting.default)
        lines.append(f"{indent}{key}: {value}")
    return "\n".join(lines) + "\n"


#: What each group of settings is for (the README's table and docs/parameters.md).
GROUP_PURPOSES = {
    "": "the node: input transport, rate cap, time budget, logs, threads",
    "image": "decoding: bit depth of 16-bit data, the largest frame accepted",
    "live_view": "the Foxglove WebSocket the node can serve",
    "imu": "the gyro's prediction of each pair",
    "susan": "the SUSAN corner detector",
    "attributes": "each feature's attribute vector",
    "dac": "the DAC network's schedules and stop rule",
    "prior": "the motion prediction DAC starts from",
    "pipeline": "resets and the track rescue",
    "rescue": "the track rescue's alignment (tuned numbers)",
    "parallax": "the parallax check and correction (tuned numbers)",
    "refine": "checks of the matches: neighbours' motion, both halves, a RANSAC model",
    "occlusion": "what the occlusion maps call a feature DAC left unmatched",
}


def _shown(value: Any) -> str:
    import json

    return repr(value) if isinstance(value, float) else json.dumps(value)


def _number(value: Any) -> str:
    """A bound as written: integers in full, others as %g."""
    return str(int(value)) if float(value).is_integer() else f"{value:g}"


def _groups() -> dict[str, list[Setting]]:
    groups: dict[str, list[Setting]] = {}
    for setting in SETTINGS:
        groups.setdefault(setting.name.split(".")[0] if "." in setting.name else "", []).append(
            setting
        )
    return groups


#: Groups of tuned numbers, which the README's table counts instead of listing.
TUNING_GROUPS = ("rescue", "parallax")


def parameter_summary_markdown() -> str:
    """The README's parameter table: each group, what it is for, its names and defaults (the
    tuning groups' count: docs/parameters.md lists them).
    """
    lines = ["| group | for | parameters (default) |", "|---|---|---|"]
    for group, settings in _groups().items():
        names = ", ".join(f"`{s.name}` {_shown(s.default)}" for s in settings)
        if group in TUNING_GROUPS:
            names = f"{len(settings)} settings `{group}.*`: docs/parameters.md"
        lines.append(f"| {group or '(none)'} | {GROUP_PURPOSES[group]} | {names} |")
    return "\n".join(lines) + "\n"


def parameter_reference_markdown() -> str:
    """``docs/parameters.md``: every setting with its default, range, access and meaning."""
    lines = [
        "# Parameters",
        "",
        "Generated from the settings table (`dac_ros/settings.py`): "
        "`python -m dac_ros.config --reference > docs/parameters.md`. The same settings are "
        "in `config/dac.yaml` (`python -m dac_ros.config`), `dac_node --help` and "
        "`dac_param describe NAME`. Read-only ones are set at start-up only (`-p`, "
        "`--params-file`); the others also on a running node, from the next frame.",
    ]
    for group, settings in _groups().items():
        lines += [
            "",
            f"## {group or 'The node'}",
            "",
            GROUP_PURPOSES[group][0].upper() + GROUP_PURPOSES[group][1:] + ".",
            "",
        ]
        lines += ["| name | default | values | meaning |", "|---|---|---|---|"]
        for s in settings:
            if s.choices:
                values = " / ".join(s.choices)
            elif s.off_or_at_least is not None:
                values = f"0 (off) or >= {_number(s.off_or_at_least)}"
            elif s.low is not None:
                values = f"{_number(s.low)} to {_number(s.high)}"
            else:
                values = ""
            if s.read_only:
                values = f"{values}, read-only" if values else "read-only"
            meaning = s.description.replace("<", "&lt;").replace(">", "&gt;").replace("|", "\\|")
            lines.append(f"| `{s.name}` | {_shown(s.default)} | {values} | {meaning} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    import sys

    if "--reference" in sys.argv[1:]:
        print(parameter_reference_markdown(), end="")
    elif "--summary" in sys.argv[1:]:
        print(parameter_summary_markdown(), end="")
    else:
        print(parameter_file_text(), end="")
