"""The study file: a base run configuration and the axes swept over it.

A study file is YAML::

    base:                         # a run's configuration, in the layout of its config.yaml
      source: {world: landmark_field, duration_s: 60.0}
      sensor: lidar
      association: {policy: mahalanobis}
    seeds: {start: 0, stop: 200}  # a range (stop excluded), a list, or a count N (0 .. N-1)
    grid:                         # every combination of these values
      source.world: [basic, landmark_field]
      noise_scale: [0.5, 1.0, 2.0]
    list:                         # and/or variants, each a mapping of axis -> value
      - {association.policy: mahalanobis}
      - {association.policy: jcbb, ekf.jacobians: first_estimates}
    figures: false                # each run's report.html and PNG figures (off by default)

``base`` is the ``ros__parameters`` mapping of a run's ``config.yaml`` (the whole file, node
``twinslam``, is accepted too), or the path of such a file relative to the study file.  An axis
is the dotted path of a run option (``source.world``, ``source.robot``, ``sensor``,
``association.policy``, ``ekf.jacobians``, ``graph.relinearize_threshold``, ``batch``, ...) or
``noise_scale``, which multiplies every standard deviation of the simulator's noise
(:class:`twinslam.sim.scenario.SimNoise`; the estimators' models follow, as they come from the
recording).  The runs are the seeds times the grid's combinations times the list's variants.

Each run's id is readable and stable: the seed and the axis values, then eight hex digits of
the hash of the run's whole option mapping (neither depends on the order of the axes in the
file), so that a changed base configuration gives new ids and a resumed study never mixes runs
of two configurations.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twinslam.compare.config import NODE, RunConfig, config_from_mapping
from twinslam.frontend.config import ROS_PARAMETERS, load_parameters, load_yaml, to_dict
from twinslam.frontend.errors import ConfigError

NOISE_SCALE = "noise_scale"
_FIELDS = ("name", "base", "seeds", "grid", "list", "figures")


class StudyError(ConfigError):
    """A study file is malformed (names the file and the field)."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a study: its id, the axis values that make it (seed included) and the whole
    option mapping a worker builds its :class:`RunConfig` from."""

    id: str
    axes: Mapping[str, Any]
    options: Mapping[str, Any]

    def config(self) -> RunConfig:
        return config_from_mapping(self.options, f"run {self.id}")


@dataclass(frozen=True)
class Study:
    """A parsed study file: its runs in order and the names of the swept axes."""

    name: str
    runs: tuple[RunSpec, ...]
    axes: tuple[str, ...]
    figures: bool
    text: str

    def __len__(self) -> int:
        return len(self.runs)


def load_study(path: Path | str) -> Study:
    """Read and check a study file; every run's configuration is built once here, so that a
    bad value is one :class:`StudyError` naming the file and the field before any work."""
    p = Path(path)
    data = load_yaml(p)
    text = p.read_text(encoding="utf-8")
    return study_from_mapping(data, where=str(p), folder=p.parent, text=text)


def study_from_mapping(
    data: Any, *, where: str = "study", folder: Path | None = None, text: str | None = None
) -> Study:
    """A :class:`Study` from a parsed study file (see the module docstring)."""
    if not isinstance(data, Mapping):
        raise StudyError(f"{where}: expected a mapping with base, seeds, grid or list")
    unknown = [k for k in data if k not in _FIELDS]
    if unknown:
        raise StudyError(
            f"{where}: unknown field {unknown[0]!r} (expected one of {', '.join(_FIELDS)})"
        )
    base = _base(data.get("base", {}), where, folder or Path("."))
    seeds = _seeds(data.get("seeds", [int(base.get("seed", 0))]), where)
    grid = _grid(data.get("grid", {}), where)
    variants = _variants(data.get("list", [{}]), where)
    figures = data.get("figures", False)
    if not isinstance(figures, bool):
        raise StudyError(f"{where}: figures must be true or false, got {figures!r}")
    name = str(data.get("name", Path(where).stem))

    keys = list(grid)
    combos = [dict(zip(keys, values, strict=True)) for values in itertools.product(*grid.values())]
    axes: list[str] = ["seed"]
    for k in [*keys, *(k for v in variants for k in v)]:
        if k not in axes:
            axes.append(k)
    runs: list[RunSpec] = []
    seen: set[str] = set()
    for variant in variants:
        for combo in combos:
            for seed in seeds:
                values = {"seed": seed, **combo, **variant}
                options = _options(base, values, where)
                spec = RunSpec(_run_id(values, options), values, options)
                if spec.id in seen:
                    raise StudyError(f"{where}: run {spec.id} appears twice (repeated axis values)")
                seen.add(spec.id)
                try:  # every run's configuration is valid before any work
                    config_from_mapping(options)
                except ConfigError as exc:
                    raise StudyError(f"{where}: run {spec.id}: {exc}") from None
                runs.append(spec)
    return Study(name, tuple(runs), tuple(axes), figures, text or json.dumps(to_dict(data)))


def _base(value: Any, where: str, folder: Path) -> dict[str, Any]:
    if isinstance(value, str):
        path = Path(value) if Path(value).is_absolute() else folder / value
        return load_parameters(path, NODE)
    if not isinstance(value, Mapping):
        raise StudyError(f"{where}: base must be a run configuration mapping or a file path")
    node = value.get(NODE)
    if isinstance(node, Mapping) and ROS_PARAMETERS in node and len(value) == 1:
        value = node[ROS_PARAMETERS]
    out: dict[str, Any] = copy.deepcopy(dict(value))
    try:
        config_from_mapping(out)
    except ConfigError as exc:
        raise StudyError(f"{where}: base: {exc}") from None
    return out


def _whole(value: Any, where: str, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise StudyError(f"{where}: {name} must be a whole number >= 0, got {value!r}")
    return value


def _seeds(value: Any, where: str) -> list[int]:
    if isinstance(value, Mapping):
        extra = [k for k in value if k not in ("start", "stop")]
        if extra or "stop" not in value:
            raise StudyError(f"{where}: seeds: give {{start: A, stop: B}} (stop excluded)")
        start = _whole(value.get("start", 0), where, "seeds.start")
        stop = _whole(value["stop"], where, "seeds.stop")
        if stop <= start:
            raise StudyError(f"{where}: seeds.stop ({stop}) must be above seeds.start ({start})")
        return list(range(start, stop))
    if isinstance(value, Sequence) and not isinstance(value, str):
        seeds = [_whole(v, where, "seeds[]") for v in value]
        if not seeds or len(set(seeds)) != len(seeds):
            raise StudyError(f"{where}: seeds: give a non-empty list without repeats")
        return seeds
    count = _whole(value, where, "seeds")
    if count == 0:
        raise StudyError(f"{where}: seeds: a count must be at least 1")
    return list(range(count))


def _axis_name(key: Any, where: str, field: str) -> str:
    if not isinstance(key, str) or not re.fullmatch(r"[a-z_][a-z0-9_]*(\.[a-z_][a-z0-9_]*)*", key):
        raise StudyError(f"{where}: {field}: {key!r} is not a run option path like source.world")
    if key == "seed":
        raise StudyError(f"{where}: {field}: sweep seeds with the 'seeds' field, not an axis")
    return key


def _grid(value: Any, where: str) -> dict[str, list[Any]]:
    if not isinstance(value, Mapping):
        raise StudyError(f"{where}: grid must map axis -> list of values")
    out: dict[str, list[Any]] = {}
    for key, values in value.items():
        name = _axis_name(key, where, "grid")
        if isinstance(values, (str, Mapping)) or not isinstance(values, Sequence) or not values:
            raise StudyError(f"{where}: grid.{name}: give a non-empty list of values")
        out[name] = list(values)
    return out


def _variants(value: Any, where: str) -> list[dict[str, Any]]:
    if not isinstance(value, Sequence) or isinstance(value, str) or not value:
        raise StudyError(f"{where}: list must be a non-empty list of mappings axis -> value")
    out: list[dict[str, Any]] = []
    for i, item in enumerate(value):
        if not isinstance(item, Mapping):
            raise StudyError(f"{where}: list[{i}] must be a mapping axis -> value")
        out.append({_axis_name(k, where, f"list[{i}]"): v for k, v in item.items()})
    return out


def _options(base: Mapping[str, Any], values: Mapping[str, Any], where: str) -> dict[str, Any]:
    """``base`` with every axis value written at its path (``noise_scale`` last)."""
    out: dict[str, Any] = copy.deepcopy(dict(base))
    for key, value in values.items():
        if key == NOISE_SCALE:
            continue
        node = out
        *parents, leaf = key.split(".")
        for part in parents:
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            elif not isinstance(child, dict):
                raise StudyError(f"{where}: axis {key}: {part} is not a section")
            node = child
        node[leaf] = copy.deepcopy(value)
    if NOISE_SCALE in values:
        out.setdefault("noise", {})["sim"] = _scaled_noise(out, values[NOISE_SCALE], where)
    return out


def _scaled_noise(options: Mapping[str, Any], scale: Any, where: str) -> dict[str, Any]:
    from dataclasses import replace

    from twinslam.sim.scenario import SimNoise

    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not scale >= 0:
        raise StudyError(f"{where}: noise_scale must be a number >= 0, got {scale!r}")
    try:
        sim = config_from_mapping(options).noise.sim or SimNoise()
    except ConfigError as exc:
        raise StudyError(f"{where}: {exc}") from None
    s = float(scale)
    landmark = sim.landmark
    if landmark is not None:
        landmark = replace(
            landmark,
            range_std_m=landmark.range_std_m * s,
            bearing_std_rad=landmark.bearing_std_rad * s,
            range_std_per_m=landmark.range_std_per_m * s,
        )
    scaled = replace(
        sim,
        wheel_rate_std_rad_s=sim.wheel_rate_std_rad_s * s,
        slip=replace(
            sim.slip,
            slip_fraction_std=sim.slip.slip_fraction_std * s,
            lateral_slip_std_m=sim.slip.lateral_slip_std_m * s,
        ),
        lidar_range_std_m=sim.lidar_range_std_m * s,
        landmark=landmark,
    )
    out: dict[str, Any] = to_dict(scaled)
    return out


def _slug(value: Any) -> str:
    text = json.dumps(value, sort_keys=True) if isinstance(value, (Mapping, list)) else str(value)
    text = Path(text).stem if "/" in text else text
    return re.sub(r"[^A-Za-z0-9.+-]+", "-", text).strip("-")[:24] or "x"


def _run_id(values: Mapping[str, Any], options: Mapping[str, Any]) -> str:
    digest = hashlib.sha1(json.dumps(options, sort_keys=True, default=str).encode()).hexdigest()
    parts = [f"s{values['seed']:04d}"]
    parts += [f"{k.split('.')[-1]}-{_slug(v)}" for k, v in sorted(values.items()) if k != "seed"]
    return "_".join([*parts, digest[:8]])


__all__ = ["NOISE_SCALE", "RunSpec", "Study", "StudyError", "load_study", "study_from_mapping"]
