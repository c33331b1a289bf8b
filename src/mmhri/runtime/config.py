"""`RuntimeConfig`: the one configuration of a running robot — what is measured is what is served.

`mmhri serve`, `mmhri live`, `mmhri trials` and `mmhri demo` all build their stage tracker
(safety distance, debouncing, staleness, quality and σ thresholds) and their perception model
from a `RuntimeConfig`, so the trials score exactly what the server serves. Defaults are the
values the trials in docs/results.md were measured with; a TOML file (`--config FILE`) changes
them, unknown keys and bad values are one error naming the key:

    checkpoint = "shipped"          # or a checkpoint directory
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

from mmhri.errors import MmhriError
from mmhri.reasoning.stage import TrackerConfig


@dataclass(frozen=True)
class RuntimeConfig:
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    checkpoint: str = "shipped"  # "shipped" or a checkpoint directory

    def checkpoint_path(self) -> Path:
        from mmhri.perception.checkpoint import shipped_checkpoint

        return shipped_checkpoint() if self.checkpoint == "shipped" else Path(self.checkpoint)

    def describe(self) -> str:
        t = self.tracker
        return (f"runtime: checkpoint {self.checkpoint}; safety distance {t.safety_distance_m:.2f} m (σ margin {t.sigma_margin:g}), "
                f"stale after {1e3 * t.stale_after_s:.0f} ms, min frame quality {t.min_quality:.2f}, gestures {t.confirm_k} of {t.confirm_n} frames")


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
    unknown = set(data) - {"tracker", "checkpoint"}
    if unknown:
        raise MmhriError(f"--config {path}: unknown key {sorted(unknown)[0]!r} (known: checkpoint, tracker)")
    tracker = TrackerConfig()
    table = data.get("tracker", {})
    if not isinstance(table, dict):
        raise MmhriError(f"--config {path}: [tracker] must be a table")
    fields = {f.name for f in dataclasses.fields(TrackerConfig)}
    for key, value in table.items():
        if key not in fields:
            raise MmhriError(f"--config {path}: unknown key tracker.{key} (known: {', '.join(sorted(fields))})")
        table[key] = _coerce(f"--config {path}: tracker.{key}", getattr(tracker, key), value)
    try:
        tracker = dataclasses.replace(tracker, **table)
    except ValueError as e:
        raise MmhriError(f"--config {path}: {e}") from None
    ck = str(checkpoint) if checkpoint is not None else data.get("checkpoint", "shipped")
    if not isinstance(ck, str):
        raise MmhriError(f"--config {path}: checkpoint must be a string")
    cfg = RuntimeConfig(tracker=tracker, checkpoint=ck)
    if cfg.checkpoint != "shipped" and not (cfg.checkpoint_path() / "config.json").is_file():
        raise MmhriError(f"checkpoint {cfg.checkpoint}: not a checkpoint directory (no config.json)")
    return cfg
