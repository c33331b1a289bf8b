"""The typed wire: `parse_radar` checks every field of a radar payload once, naming the bad key."""

import numpy as np
import pytest

from mmhri.policy.protocol import check_observation, fake_observation
from mmhri.policy.wire import ObservationError, parse_radar


def _processed(k: int = 4) -> dict:
    return {
        "rd_db": np.zeros((8, 16), np.float32),
        "points": np.ones((k, 5), np.float32),
        "valid": np.ones(k, bool),
        "t_s": 1.5,
    }


def test_a_processed_and_a_raw_payload_parse():
    frame = parse_radar(_processed())
    assert frame is not None and frame.adc is None and frame.t_s == 1.5 and frame.received == 1.0
    assert frame.points is not None and frame.points.dtype == np.float32 and frame.points.shape == (4, 5)
    raw = parse_radar({"adc": np.zeros((2, 6), np.int16), "complete": False})
    assert raw is not None and raw.adc is not None and raw.adc.shape == (12,) and raw.received == 0.0
    assert raw.t_s is None  # no client clock: the server uses its own
    assert parse_radar({"adc": np.zeros(3, np.int16), "t_s": float("nan"), "received": 0.25}).t_s is None
    assert parse_radar(None) is None
    obs = fake_observation(radar=_processed())
    assert check_observation(obs) is obs


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"points": np.ones((4, 3), np.float32)}, "['points'] must be numbers of shape [K, 5], got float32[4, 3]"),
        ({"valid": np.ones(3, bool)}, "['valid'] must be bool [4] (one per point), got bool[3]"),
        ({"valid": np.ones(4, np.int8)}, "['valid'] must be bool [4]"),
        ({"rd_db": np.zeros(8, np.float32)}, "['rd_db'] must be float [range, doppler]"),
        ({"rd_db": np.full((2, 2), np.nan, np.float32)}, "['rd_db'] has NaN or inf"),
        ({"points": np.full((4, 5), np.inf, np.float32)}, "['points'] has NaN or inf"),
        ({"received": 1.5}, "['received'] must be a number in [0, 1]"),
        ({"received": True}, "['received'] must be a number in [0, 1]"),
        ({"adc": np.zeros(4, np.float32)}, "['adc'] must be int16 words, got float32"),
        ({"points": None, "adc": None}, "must be a map with 'adc' or 'rd_db'/'points'/'valid'"),
    ],
)
def test_every_bad_field_is_one_error_naming_it(change, message):
    radar = _processed()
    for key, value in change.items():
        if value is None:
            radar.pop(key, None)
        else:
            radar[key] = value
    with pytest.raises(ObservationError) as e:
        parse_radar(radar)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_a_payload_that_is_not_a_map():
    with pytest.raises(ObservationError, match="must be a map"):
        parse_radar([1, 2, 3])
