"""TI mmWave SDK CLI configuration files (`.cfg`) <-> `RadarConfig`.

The CLI format is one command per line, `%` starts a comment. Commands that set the RF front end
and the raw data path are interpreted; commands of the SDK's on-chip processing chain (CFAR, GUI
monitors, ...) do not change the raw ADC data and are ignored; anything else is rejected with its
line number, so a typo never silently changes the radar.

TI units in the file: GHz, us, MHz/us, ksps, ms. `RadarConfig` holds SI units.
"""

from __future__ import annotations

import math
from pathlib import Path

from mmhri.errors import ConfigError, MmhriError
from mmhri.radar.config import MAX_TX, Profile, RadarConfig

# Commands of the SDK demo that do not affect the raw ADC stream.
IGNORED_COMMANDS = frozenset(
    {
        "sensorStop",
        "sensorStart",
        "flushCfg",
        "lowPower",
        "guiMonitor",
        "cfarCfg",
        "cfarFovCfg",
        "aoaFovCfg",
        "multiObjBeamForming",
        "clutterRemoval",
        "calibDcRangeSig",
        "extendedMaxVelocity",
        "lvdsStreamCfg",
        "nearFieldCfg",
        "measureRangeBiasAndRxChanPhase",
        "CQRxSatMonitor",
        "CQSigImgMonitor",
        "analogMonitor",
        "calibData",
        "bpmCfg",
        "peakGrouping",
        "idlePeriod",
        "configDataPort",
        "queryDemoStatus",
        "antGeometry0",
        "antGeometry1",
        "antPhaseRot",
        "fovCfg",
        "compressionCfg",
        "dbScanCfg",
        "trackingCfg",
        "staticBoundaryBox",
        "boundaryBox",
        "gatingParam",
        "stateParam",
        "allocationParam",
        "maxAcceleration",
        "presenceBoundaryBox",
        "sensorPosition",
        "mpdBoundaryBox",
        "clusterCfg",
        "baudRate",
    }
)

# Number of arguments of each interpreted command.
_ARITY = {
    "dfeDataOutputMode": (1,),
    "channelCfg": (3,),
    "adcCfg": (2,),
    "adcbufCfg": (5,),
    "profileCfg": (14,),
    "chirpCfg": (8,),
    "frameCfg": (7,),
    "compRangeBiasAndRxChanPhase": None,  # 1 + 2 * n_virtual, checked later
}


def _mask_bits(mask: int) -> tuple[int, ...]:
    return tuple(i for i in range(8) if mask >> i & 1)


def parse_cfg_text(text: str, board: str = "IWR1843BOOST", source: str = "<cfg>") -> RadarConfig:
    """Parse CLI text into a validated `RadarConfig`; errors name the line."""
    seen: dict[str, tuple[int, list[float]]] = {}
    profiles: dict[int, tuple[int, list[float]]] = {}
    chirps: list[tuple[int, list[float]]] = []
    for line_no, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("%", 1)[0].strip()
        if not line:
            continue
        cmd, *args = line.split()
        where = f"{source}:{line_no}"
        if cmd in IGNORED_COMMANDS:
            continue
        if cmd not in _ARITY:
            raise ConfigError(f"{where}: unknown command {cmd!r}")
        arity = _ARITY[cmd]
        if arity is not None and len(args) not in arity:
            raise ConfigError(f"{where}: {cmd} takes {arity[0]} arguments, got {len(args)}")
        values = []
        for tok in args:
            try:
                v = float(tok)
            except ValueError:
                raise ConfigError(f"{where}: malformed number {tok!r} in {cmd}") from None
            if not math.isfinite(v):  # nan, inf, 1e400: no radar parameter is one
                raise ConfigError(f"{where}: {tok!r} in {cmd} is not a finite number")
            values.append(v)
        if cmd == "profileCfg":
            profiles[int(values[0])] = (line_no, values)
        elif cmd == "chirpCfg":
            chirps.append((line_no, values))
        else:
            seen[cmd] = (line_no, values)

    for required in ("channelCfg", "frameCfg"):
        if required not in seen:
            raise ConfigError(f"{source}: missing {required}")
    if not profiles:
        raise ConfigError(f"{source}: missing profileCfg")
    if not chirps:
        raise ConfigError(f"{source}: missing chirpCfg")

    if "dfeDataOutputMode" in seen and int(seen["dfeDataOutputMode"][1][0]) != 1:
        line_no, v = seen["dfeDataOutputMode"]
        raise ConfigError(
            f"{source}:{line_no}: dfeDataOutputMode {int(v[0])} (advanced frames) is not supported; use 1 (frame mode)"
        )

    _, ch = seen["channelCfg"]
    rx_enabled = _mask_bits(int(ch[0]))
    tx_enabled = _mask_bits(int(ch[1]))

    adc_complex, adc_bits = True, 16
    if "adcCfg" in seen:
        line_no, (bits_code, fmt) = seen["adcCfg"]
        adc_bits = {0: 12, 1: 14, 2: 16}.get(int(bits_code), -1)
        if adc_bits < 0:
            raise ConfigError(f"{source}:{line_no}: adcCfg numADCBits must be 0, 1 or 2")
        adc_complex = int(fmt) != 0
    adcbuf_sample_swap = False
    if "adcbufCfg" in seen:
        line_no, v = seen["adcbufCfg"]
        if int(v[1]) == 1 and adc_complex:
            raise ConfigError(f"{source}:{line_no}: adcbufCfg says real samples but adcCfg says complex")
        adcbuf_sample_swap = int(v[2]) == 1  # SampleSwap 1: Q in LSB, I in MSB

    line_no, fr = seen["frameCfg"]
    chirp_start, chirp_end = int(fr[0]), int(fr[1])
    if chirp_end < chirp_start:
        raise ConfigError(f"{source}:{line_no}: frameCfg chirp end index {chirp_end} < start {chirp_start}")
    by_index: dict[int, tuple[int, list[float]]] = {}
    for c_line, c in chirps:
        for idx in range(int(c[0]), int(c[1]) + 1):
            by_index[idx] = (c_line, c)
    tx_per_slot, profile_ids = [], set()
    for idx in range(chirp_start, chirp_end + 1):
        if idx not in by_index:
            raise ConfigError(f"{source}:{line_no}: frameCfg uses chirp {idx}, which no chirpCfg defines")
        c_line, c = by_index[idx]
        bits = _mask_bits(int(c[7]))
        if len(bits) != 1:
            raise ConfigError(
                f"{source}:{c_line}: chirpCfg TX mask {int(c[7])} enables {len(bits)} TX; "
                "only TDM-MIMO (one TX per chirp) is supported"
            )
        if any(c[3:7]):
            raise ConfigError(f"{source}:{c_line}: chirpCfg variations (start freq, slope, idle, ADC start) must be 0")
        tx_per_slot.append(bits[0])
        profile_ids.add(int(c[2]))
    if len(tx_per_slot) > MAX_TX or max(tx_per_slot) >= MAX_TX:
        raise ConfigError(
            f"{source}:{line_no}: the frame uses {len(tx_per_slot)} chirps on TX {tx_per_slot}; "
            f"the IWR1843 has {MAX_TX} TX (0..{MAX_TX - 1}), one chirp each per loop"
        )
    if len(profile_ids) != 1:
        raise ConfigError(
            f"{source}:{line_no}: the frame's chirps use several profiles {sorted(profile_ids)}; one is supported"
        )
    pid = profile_ids.pop()
    if pid not in profiles:
        raise ConfigError(f"{source}: chirps use profile {pid}, which no profileCfg defines")
    p_line, p = profiles[pid]
    profile = Profile(
        profile_id=pid,
        start_freq_hz=p[1] * 1e9,
        idle_time_s=p[2] * 1e-6,
        adc_start_time_s=p[3] * 1e-6,
        ramp_end_time_s=p[4] * 1e-6,
        tx_out_power_backoff=int(p[5]),
        tx_phase_shifter=int(p[6]),
        slope_hz_per_s=p[7] * 1e12,
        tx_start_time_s=p[8] * 1e-6,
        n_samples=int(p[9]),
        sample_rate_hz=p[10] * 1e3,
        hpf1_corner=int(p[11]),
        hpf2_corner=int(p[12]),
        rx_gain_db=int(p[13]),
    )
    n_virtual = len(tx_per_slot) * len(rx_enabled)
    calibration: tuple[complex, ...] = ()  # () : none in the file
    range_bias_m = 0.0
    if "compRangeBiasAndRxChanPhase" in seen:
        c_line, v = seen["compRangeBiasAndRxChanPhase"]
        n_pairs = (len(v) - 1) // 2
        if len(v) % 2 != 1 or n_pairs < n_virtual:
            raise ConfigError(
                f"{source}:{c_line}: compRangeBiasAndRxChanPhase needs 1 + 2 x {n_virtual} numbers, got {len(v)}"
            )
        range_bias_m = v[0]
        calibration = tuple(complex(v[1 + 2 * i], v[2 + 2 * i]) for i in range(n_virtual))

    try:
        return RadarConfig(
            profile=profile,
            tx_per_slot=tuple(tx_per_slot),
            rx_enabled=rx_enabled,
            tx_enabled=tx_enabled,
            n_loops=int(fr[2]),
            n_frames=int(fr[3]),
            frame_period_s=fr[4] * 1e-3,
            trigger_select=int(fr[5]),
            frame_trigger_delay_s=fr[6] * 1e-3,
            adc_bits=adc_bits,
            adc_complex=adc_complex,
            adcbuf_sample_swap=adcbuf_sample_swap,
            rx_phase_calibration=calibration,
            range_bias_m=range_bias_m,
            board=board,
        )
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}") from None


def load_cfg(path: str | Path, board: str = "IWR1843BOOST") -> RadarConfig:
    """Read a `.cfg` file; a missing or unreadable file is a one-line `MmhriError`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise MmhriError(f"{path}: no such file") from None
    except OSError as e:
        raise MmhriError(f"{path}: cannot read ({e.strerror})") from None
    return parse_cfg_text(text, board=board, source=str(path))


def _num(x: float) -> str:
    return f"{x:.6g}"


def to_cfg_text(cfg: RadarConfig) -> str:
    """CLI text that `parse_cfg_text` reads back to an equal `RadarConfig`."""
    p = cfg.profile
    rx_mask = sum(1 << r for r in cfg.rx_enabled)
    tx_mask = sum(1 << t for t in cfg.tx_enabled)
    lines = [
        "% mmHRI radar configuration (TI mmWave SDK CLI format)",
        "sensorStop",
        "flushCfg",
        "dfeDataOutputMode 1",
        f"channelCfg {rx_mask} {tx_mask} 0",
        f"adcCfg 2 {1 if cfg.adc_complex else 0}",
        f"adcbufCfg -1 {0 if cfg.adc_complex else 1} {1 if cfg.adcbuf_sample_swap else 0} 1 1",
        "profileCfg "
        + " ".join(
            [
                str(p.profile_id),
                _num(p.start_freq_hz / 1e9),
                _num(p.idle_time_s * 1e6),
                _num(p.adc_start_time_s * 1e6),
                _num(p.ramp_end_time_s * 1e6),
                str(p.tx_out_power_backoff),
                str(p.tx_phase_shifter),
                _num(p.slope_hz_per_s / 1e12),
                _num(p.tx_start_time_s * 1e6),
                str(p.n_samples),
                _num(p.sample_rate_hz / 1e3),
                str(p.hpf1_corner),
                str(p.hpf2_corner),
                str(p.rx_gain_db),
            ]
        ),
    ]
    for slot, tx in enumerate(cfg.tx_per_slot):
        lines.append(f"chirpCfg {slot} {slot} {p.profile_id} 0 0 0 0 {1 << tx}")
    lines.append(
        f"frameCfg 0 {cfg.n_tx - 1} {cfg.n_loops} {cfg.n_frames} {_num(cfg.frame_period_s * 1e3)} "
        f"{cfg.trigger_select} {_num(cfg.frame_trigger_delay_s * 1e3)}"
    )
    coeffs = " ".join(f"{_num(c.real)} {_num(c.imag)}" for c in cfg.rx_phase_calibration)
    lines.append(f"compRangeBiasAndRxChanPhase {_num(cfg.range_bias_m)} {coeffs}")
    lines.append("sensorStart")
    return "\n".join(lines) + "\n"
