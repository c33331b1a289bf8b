import numpy as np
import pytest

from mmhri.sim.scene import scene_from_dict


@pytest.fixture(scope="session")
def anechoic():
    """A scene without multipath, arms, curtains or furniture: only what a test puts in it."""
    return scene_from_dict(
        {
            "name": "anechoic",
            "arms": {"enabled": False},
            "room": {
                "x_m": [-6.0, 6.0],
                "y_m": [-1.0, 9.0],
                "height_m": 4.0,
                "wall_rcs_m2": 0.0,
                "reflection": {"side": 0.0, "back": 0.0, "front": 0.0, "floor": 0.0, "ceiling": 0.0},
            },
        },
        "anechoic.toml",
    )


def rd_peak(proc, frame):
    """(peak dB, range m, velocity m/s) of the RD map's strongest cell."""
    spectrum, rd = proc.rd.process(frame)
    r, d = np.unravel_index(np.argmax(rd), rd.shape)
    return float(rd[r, d]), float(proc.rd.range_m[r]), float(proc.rd.velocity_mps[d])
