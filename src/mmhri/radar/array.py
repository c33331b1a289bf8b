"""Antenna layouts as data, and the virtual array they form under a given TX order.

Positions are index coordinates (a_x, a_z) in half wavelengths (DESIGN.md): a_x grows toward +x
(the radar's right), a_z grows toward +z (up). The DSP never special-cases a board: it reads the
virtual array built here.

Virtual channel numbering (one definition, used everywhere): ``v = slot * n_rx + rx`` where
``slot`` is the TX's position in the frame's chirp sequence (chirpCfg order) and ``rx`` the
receiver index among the enabled receivers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BoardGeometry:
    """Physical TX and RX positions of one board, in half wavelengths.

    tx_positions[i] is the position of physical TX i (mask bit i); rx_positions[j] of RX j.
    """

    name: str
    tx_positions: tuple[tuple[int, int], ...]
    rx_positions: tuple[tuple[int, int], ...]
    note: str = ""


# IWR1843BOOST: four RX at λ/2 in a row; TX0 and TX2 2λ apart in azimuth; TX1 between them and
# λ/2 up. With the standard chirp order TX0 -> TX2 -> TX1 this gives the 8-element azimuth row
# a_x = 0..7 and the elevated row a_x = 2..5, a_z = 1 of DESIGN.md.
IWR1843BOOST = BoardGeometry(
    name="IWR1843BOOST",
    tx_positions=((0, 0), (2, 1), (4, 0)),
    rx_positions=((0, 0), (1, 0), (2, 0), (3, 0)),
    note="antennas on PCB; 8-element azimuth row + 4-element elevated row",
)

# IWR1843AOP (antenna on package): TX at λ/2 in azimuth, RX stacked at λ/2 vertically (RX0 on
# top), a 3 x 4 virtual grid with 3 elements per row and 4 rows.
IWR1843AOP = BoardGeometry(
    name="IWR1843AOP",
    tx_positions=((0, 0), (1, 0), (2, 0)),
    rx_positions=((0, 3), (0, 2), (0, 1), (0, 0)),
    note="antennas on package; 3 x 4 virtual grid",
)

BOARDS: dict[str, BoardGeometry] = {b.name: b for b in (IWR1843BOOST, IWR1843AOP)}


@dataclass(frozen=True)
class VirtualArray:
    """Index coordinates of each virtual channel.

    Attributes:
        a_x: int [n_virtual], azimuth index in half wavelengths.
        a_z: int [n_virtual], elevation index in half wavelengths.
        tx_slots: physical TX index of each slot in the chirp order, [n_tx].
        n_rx: number of enabled receivers.
    """

    a_x: np.ndarray
    a_z: np.ndarray
    tx_slots: tuple[int, ...]
    n_rx: int

    @property
    def n_virtual(self) -> int:
        return int(self.a_x.size)

    def slot_of_channel(self) -> np.ndarray:
        """TX slot (0..n_tx-1) of each virtual channel, int [n_virtual]."""
        return np.arange(self.n_virtual) // self.n_rx

    def rows(self) -> dict[int, np.ndarray]:
        """Channels grouped by a_z, each sorted by a_x: {a_z: channel indices}."""
        out = {}
        for az in np.unique(self.a_z):
            ch = np.flatnonzero(self.a_z == az)
            out[int(az)] = ch[np.argsort(self.a_x[ch], kind="stable")]
        return out

    def as_dict(self) -> dict:
        return {
            "tx_slots": list(self.tx_slots),
            "a_x": self.a_x.tolist(),
            "a_z": self.a_z.tolist(),
        }


def virtual_array(board: BoardGeometry, tx_slots: tuple[int, ...], rx_enabled: tuple[int, ...]) -> VirtualArray:
    """The virtual array for TX transmitted in order ``tx_slots`` and receivers ``rx_enabled``."""
    a_x, a_z = [], []
    for tx in tx_slots:
        tx_x, tx_z = board.tx_positions[tx]
        for rx in rx_enabled:
            rx_x, rx_z = board.rx_positions[rx]
            a_x.append(tx_x + rx_x)
            a_z.append(tx_z + rx_z)
    return VirtualArray(
        a_x=np.asarray(a_x, dtype=np.int64),
        a_z=np.asarray(a_z, dtype=np.int64),
        tx_slots=tuple(tx_slots),
        n_rx=len(rx_enabled),
    )
