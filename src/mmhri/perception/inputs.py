"""Model inputs from radar arrays: normalised RT/DT views and capped, sorted point stacks.

One definition for training (batched, from a loaded split), evaluation and streaming:

- RDT window [T, R, D] in dB -> (dB − mean of the frames' median) / 20, clipped to [−1, 4],
  Doppler max-pooled by 2; RT view [D/2, R, T] and DT view [R, D/2, T] (`mmhri.dsp.rdt`).
- one RD map [R, D] in dB, for the frame-wise stream -> (dB − its own median) / 20, clipped and
  pooled the same way, [R, D/2] (a frame's encoding then never depends on its window).
- point stack [4·K, 6] (x, y, z, v, energy dB, age) -> the `max_points` strongest valid points,
  features x, y, z (m), v (m/s), (energy − strongest) / 20, age / 3; mask for the rest.
"""

from __future__ import annotations

import torch

from mmhri.dsp.rdt import DOPPLER_TIME_AXES, RANGE_TIME_AXES, view_axes

RD_SCALE_DB = 20.0


def frame_floor_db(rd: torch.Tensor) -> torch.Tensor:
    """Median of each RD map [..., R, D] -> [...] (the frame's noise floor)."""
    return rd.flatten(-2).float().median(dim=-1).values


def rdt_views(
    rdt: torch.Tensor, floors: torch.Tensor, doppler_pool: int = 2, channels_last: bool = False
) -> tuple[torch.Tensor, torch.Tensor]:
    """RDT [..., T, R, D] dB and per-frame floors [..., T] -> contiguous views for the U-Nets.

    Normalised as (dB − mean floor of the window) / 20, clipped to [−1, 4]; Doppler max-pooled by
    `doppler_pool`. Returns RT [..., D', R, T] and DT [..., R, D', T]; `channels_last`: stored
    channels fastest (RT as [..., R, T, D'], DT as [..., D', T, R] in memory), the layout the
    streaming U-Nets convolve in, so they need no copy of their own.
    """
    x = _normalised(rdt, floors.float().mean(-1)[..., None], doppler_pool)
    if channels_last:  # [T, R, D'] -> stored [R, T, D'] / [D', T, R], then read as [D', R, T] / [R, D', T]
        rt = x.permute(view_axes(x.ndim, (1, 0, 2))).contiguous().permute(view_axes(x.ndim, (2, 0, 1)))
        dt = x.permute(view_axes(x.ndim, (2, 0, 1))).contiguous().permute(view_axes(x.ndim, (2, 0, 1)))
        return rt, dt
    rt = x.permute(view_axes(x.ndim, RANGE_TIME_AXES)).contiguous()
    dt = x.permute(view_axes(x.ndim, DOPPLER_TIME_AXES)).contiguous()
    return rt, dt


def frame_maps(rd: torch.Tensor, floors: torch.Tensor, doppler_pool: int = 2) -> torch.Tensor:
    """RD maps [..., R, D] dB and their floors [...] -> [..., R, D'] each normalised by its own floor."""
    return _normalised(rd, floors.float(), doppler_pool)


def doppler_pooled(rd: torch.Tensor, doppler_pool: int) -> torch.Tensor:
    """RD maps [..., R, D] dB -> float32 [..., R, D / doppler_pool], each Doppler group's max.
    Pooling commutes with the normalisation (both monotone), so a stream can pool each map once
    when it arrives and normalise the pooled window (`rdt_views(..., doppler_pool=1)`): the same
    numbers, bit for bit."""
    x = rd.float()
    return x.unflatten(-1, (-1, doppler_pool)).amax(-1) if doppler_pool > 1 else x


def _normalised(rd: torch.Tensor, floor_db: torch.Tensor, doppler_pool: int) -> torch.Tensor:
    """(dB − floor) / 20 clipped to [−1, 4], Doppler max-pooled; `floor_db` broadcasts over the last two axes."""
    return ((doppler_pooled(rd, doppler_pool) - floor_db[..., None, None]) / RD_SCALE_DB).clamp(-1.0, 4.0)


MIN_RANK_RANGE_M = 0.3  # (the range a point's rank is compensated from, at least: the radar's near field)


def point_inputs(
    stack: torch.Tensor,
    mask: torch.Tensor,
    max_points: int,
    stack_frames: int = 4,
    rank_db_per_decade: float = 0.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """stack [..., N, 6], mask [..., N] -> (features [..., max_points, 6], mask [..., max_points]).

    The `max_points` kept are the strongest by energy plus `rank_db_per_decade` x log10(slant
    range / 1 m) (0: energy alone; 40: the radar equation's R^4 undone, so a far person's weaker
    returns are not all cut by near clutter); the energy feature itself stays the measured one."""
    energy = stack[..., 4].masked_fill(~mask, float("-inf"))
    n = min(max_points, stack.shape[-2])
    rank = energy
    if rank_db_per_decade and n < stack.shape[-2]:
        rank = energy + rank_db_per_decade * stack[..., :3].norm(dim=-1).clamp(min=MIN_RANK_RANGE_M).log10()
    top = rank.topk(n, dim=-1).indices
    pts = stack.gather(-2, top[..., None].expand(*top.shape, stack.shape[-1]))
    m = mask.gather(-1, top)
    strongest = energy.amax(-1, keepdim=True).clamp(min=-1e4)
    feats = torch.cat(
        [
            pts[..., :4],
            ((pts[..., 4:5] - strongest[..., None]) / RD_SCALE_DB),
            pts[..., 5:6] / max(stack_frames - 1, 1),
        ],
        dim=-1,
    )
    feats = torch.where(m[..., None], feats, torch.zeros_like(feats))
    if n < max_points:
        pad = max_points - n
        feats = torch.cat([feats, feats.new_zeros(*feats.shape[:-2], pad, feats.shape[-1])], dim=-2)
        m = torch.cat([m, m.new_zeros(*m.shape[:-1], pad)], dim=-1)
    return feats, m
