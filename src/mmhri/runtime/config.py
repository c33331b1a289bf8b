"""`RuntimeConfig`: the one configuration of a running robot — what is measured is what is served.

`mmhri serve`, `mmhri live`, `mmhri trials` and `mmhri demo` all build their stage tracker
(safety distance, debouncing, staleness, quality and σ thresholds) and their perception model
from a `RuntimeConfig`, so the trials score exactly what the server serves. Defaults are the
values the trials in docs/results.md were measured with; a TOML file (`--config FILE`) changes
them, unknown keys and bad values are one error naming the key:

    checkpoint = "shipped"          # or a checkpoint directory
    hold_unless_acting = true       # idle, wait, pause: hold the arms whatever the policy answers
    compile_perception = false      # true: the perception step compiled for this CPU (a slow CPU's robot)
    [tracker]
    safety_distance_m = 1.2
    stale_after_s = 0.35

Every command prints the configuration it runs with (`describe()`) before it starts.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from mmhri.dsp.pointcloud import DEFAULT_THRESHOLD_DB, DEFAULT_TOP_K
from mmhri.errors import MmhriError
from mmhri.reasoning.proximity import ProximityConfig
from mmhri.reasoning.stage import TrackerConfig


@dataclass(frozen=True)
class RuntimeConfig:
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    proximity: ProximityConfig = field(default_factory=ProximityConfig)
    checkpoint: str = "shipped"  # "shipped" or a checkpoint directory
    hold_unless_acting: bool = True  # idle, wait, pause: the session holds the arms, whatever the policy says
    # the perception step compiled for this CPU at start (`Perceiver(compiled=True)`: the same outputs
    # within float rounding, ~1.6x faster a whole step; minutes to start the first time on a machine, seconds after)
    compile_perception: bool = False

    def session(self, policy=None, perceiver=None, radar_cfg=None, clock=None):
        """A `RobotSession` with this configuration's tracker and proximity check, and with a radar
        configuration the DSP options the checkpoint was trained on (`dsp_options`)."""
        import time

        from mmhri.runtime.session import RobotSession

        return RobotSession(
            policy,
            perceiver,
            radar_cfg,
            self.tracker,
            clock=clock or time.monotonic,
            proximity=self.proximity,
            hold_unless_acting=self.hold_unless_acting,
            dsp_options=self.dsp_options() if radar_cfg is not None else None,
        )

    def dsp_options(self) -> dict:
        """The DSP options the checkpoint's training data was made with (its point cloud's
        threshold and size, the range span): the served DSP is the trained one."""
        from mmhri.perception.checkpoint import trained_dsp_options

        return trained_dsp_options(self.checkpoint_path())

    def checkpoint_path(self) -> Path:
        from mmhri.perception.checkpoint import shipped_checkpoint

        return shipped_checkpoint() if self.checkpoint == "shipped" else Path(self.checkpoint)

    def load_model(self, radar_cfg=None):
        """The perception model, checked against the radar profile it will see (one-line error)."""
        from mmhri.perception.checkpoint import check_radar_profile, load_checkpoint

        model, meta = load_checkpoint(self.checkpoint_path())
        if radar_cfg is not None:
            check_radar_profile(meta, radar_cfg, f"checkpoint {self.checkpoint}")
        return model

    def perceiver(self, model, range_bins: int | None = None, doppler_bins: int | None = None):
        """A streaming perceiver of `model` (`load_model`) as this configuration serves it."""
        from mmhri.perception.streaming import Perceiver

        return Perceiver(model, range_bins, doppler_bins, compiled=self.compile_perception)

    def describe(self) -> str:
        t = self.tracker
        dsp = self.dsp_options()
        threshold_db, top_k = dsp.get("threshold_db", DEFAULT_THRESHOLD_DB), dsp.get("top_k", DEFAULT_TOP_K)
        return (
            f"runtime: checkpoint {self.checkpoint} (its DSP: the {top_k} strongest cells {threshold_db:g} dB above "
            f"the noise floor); safety distance {t.safety_distance_m:.2f} m (σ margin {t.sigma_margin:g}), "
            f"stale after {1e3 * t.stale_after_s:.0f} ms, min frame quality {t.min_quality:.2f}, gestures "
            f"{t.confirm_k} of {t.confirm_n} frames; "
            f"proximity check {'on' if self.proximity.enabled else 'OFF'} (≥ {self.proximity.min_points} moving "
            f"returns ≥ {self.proximity.min_speed_mps:g} m/s); "
            f"{'arms held' if self.hold_unless_acting else 'the policy alone decides'} when the instruction does not "
            "let the robot act; perception step "
            + (
                "compiled for this CPU at start (minutes the first time on a machine, seconds after)"
                if self.compile_perception
                else "eager"
            )
        )


def _coerce(name: str, default, value):
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    else:
        ok = isinstance(value, type(default))
    if not ok:
        raise MmhriError(f"{name}: expected {type(default).__name__}, got {value!r}")
    return value


def _table(path, data: dict, name: str, default):
    """The dataclass `default` with the TOML table `name` applied, every key and value checked."""
    table = data.get(name, {})
    if not isinstance(table, dict):
        raise MmhriError(f"--config {path}: [{name}] must be a table")
    fields = {f.name for f in dataclasses.fields(default)}
    values = {}
    for key, value in table.items():
        if key not in fields:
            raise MmhriError(f"--config {path}: unknown key {name}.{key} (known: {', '.join(sorted(fields))})")
        if key == "exclude_m":
            if not isinstance(value, list) or not all(
                isinstance(b, list) and len(b) == 6 and all(isinstance(v, (int, float)) for v in b) for b in value
            ):
                raise MmhriError(f"--config {path}: {name}.{key} must be a list of [x0, x1, y0, y1, z0, z1] boxes")
            values[key] = tuple(tuple(float(v) for v in b) for b in value)
        else:
            values[key] = _coerce(f"--config {path}: {name}.{key}", getattr(default, key), value)
    try:
        return dataclasses.replace(default, **values)
    except ValueError as e:
        raise MmhriError(f"--config {path}: {e}") from None


def runtime_config(path: str | Path | None = None, checkpoint: str | Path | None = None) -> RuntimeConfig:
    """The runtime configuration: defaults, then the TOML file at `path`, then a CLI `checkpoint`."""
    data: dict = {}
    if path is not None:
        try:
            data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise MmhriError(f"--config {path}: no such file") from None
        except (UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
            raise MmhriError(f"--config {path}: not a valid UTF-8 TOML file ({e})") from None
    known = {"tracker", "proximity", "checkpoint", "hold_unless_acting", "compile_perception"}
    unknown = set(data) - known
    if unknown:
        raise MmhriError(f"--config {path}: unknown key {sorted(unknown)[0]!r} (known: {', '.join(sorted(known))})")
    tracker = _table(path, data, "tracker", TrackerConfig())
    proximity = _table(path, data, "proximity", ProximityConfig())
    ck = str(checkpoint) if checkpoint is not None else data.get("checkpoint", "shipped")
    if not isinstance(ck, str):
        raise MmhriError(f"--config {path}: checkpoint must be a string")
    hold = bool(_coerce(f"--config {path}: hold_unless_acting", True, data.get("hold_unless_acting", True)))
    compiled = bool(_coerce(f"--config {path}: compile_perception", False, data.get("compile_perception", False)))
    cfg = RuntimeConfig(
        tracker=tracker, proximity=proximity, checkpoint=ck, hold_unless_acting=hold, compile_perception=compiled
    )
    if cfg.checkpoint != "shipped":
        if not (cfg.checkpoint_path() / "config.json").is_file():
            raise MmhriError(f"checkpoint {cfg.checkpoint}: not a checkpoint directory (no config.json)")
        from mmhri.perception.checkpoint import load_checkpoint

        load_checkpoint(cfg.checkpoint_path())  # a broken checkpoint is one error now, not in a worker later
    return cfg
