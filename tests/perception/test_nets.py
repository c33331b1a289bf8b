import shutil

import numpy as np
import pytest
import torch

from mmhri.data.format import Dataset
from mmhri.errors import InvalidConfig
from mmhri.perception.data import SplitTensors
from mmhri.perception.drp import RDT_STREAMS, DRPModel, class_probabilities
from mmhri.perception.nets.mssm import MEMORY_FORMS, MSSM
from mmhri.perception.nets.point_transformer import PointTransformerEncoder
from mmhri.perception.pose_track import points_seen
from mmhri.perception.root_hold import hold_roots
from mmhri.perception.root_track import frame_evidence
from mmhri.perception.streaming import Perceiver

from .conftest import tiny_config


@pytest.mark.parametrize("form", MEMORY_FORMS)
def test_mssm_loop_equals_stepping_and_follows_its_equations(form):
    torch.manual_seed(0)
    m = MSSM(6, form)
    x = torch.randn(2, 5, 6)
    y, h = m(x)
    hs, ys = None, []
    for t in range(5):
        yt, hs = m.step(x[:, t], hs)
        ys.append(yt)
    torch.testing.assert_close(torch.stack(ys, 1), y)
    torch.testing.assert_close(hs, h)
    a, b, c, d = torch.sigmoid(m.g_a(x[:, 1])), m.g_b(x[:, 1]), m.g_c(x[:, 1]), m.g_d(x[:, 1])
    h0 = m.g_b(x[:, 0]) * x[:, 0]
    gain = 1 - a if form == "bounded" else 1
    torch.testing.assert_close(y[:, 1], c * (a * h0 + gain * b * x[:, 1]) + d * x[:, 1])


def test_bounded_memory_cannot_drift_where_the_papers_does():
    """A memory that learned a ≈ 1 over a long stream: the paper's state grows as 1 / (1 − a), the
    bounded one stays within max |b x|, and a constant input keeps it at b x from the first frame."""
    torch.manual_seed(0)
    x = torch.rand(1, 1, 6).expand(1, 3000, 6) + 0.05 * torch.randn(1, 3000, 6)
    sizes = {}
    for form in MEMORY_FORMS:
        m = MSSM(6, form)
        with torch.no_grad():
            m.g_a.weight.zero_()
            m.g_a.bias.fill_(6.0)  # a = 0.9975: a time constant of 400 frames
            _, h = m(x)
            bx = m.g_b(x) * x
        sizes[form] = (h.abs().max() / bx.abs().max()).item()
    assert sizes["bounded"] <= 1.0
    assert sizes["paper"] > 50  # hundreds of frames of input summed
    m = MSSM(6, "bounded")
    steady = x[:, :1].expand(1, 40, 6)
    with torch.no_grad():
        _, h = m(steady)
        torch.testing.assert_close(h, (m.g_b(steady) * steady)[:, -1])


def test_mssm_rejects_an_unknown_form():
    with pytest.raises(ValueError, match="form"):
        MSSM(6, "lstm")


def test_point_transformer_ignores_invalid_points():
    torch.manual_seed(0)
    enc = PointTransformerEncoder(3, dim=8, out_dim=12, k=4, n_down=8).eval()
    pts = torch.randn(1, 20, 6)
    mask = torch.zeros(1, 20, dtype=torch.bool)
    mask[0, :10] = True
    a = enc(pts, mask)
    junk = pts.clone()
    junk[0, 10:] = 1e3  # invalid rows may hold anything
    torch.testing.assert_close(enc(junk, mask), a)
    empty = enc(pts, torch.zeros_like(mask))
    assert torch.isfinite(empty).all()


@pytest.mark.parametrize("rdt_stream", RDT_STREAMS)
def test_gradients_reach_every_stream(tiny_dataset, rdt_stream):
    model = DRPModel(tiny_config(rdt_stream=rdt_stream))
    data = SplitTensors.for_model(Dataset(tiny_dataset), "train", model.cfg)
    inputs, targets = data.batch(torch.arange(8)[None] + 2)
    out = model(inputs)
    (out["action_logits"].sum() + out["active_logit"].sum() + out["pose_m"].sum()).backward()
    names = ["rt.reduce.0.weight", "dt.reduce.0.weight", "rpc.embed.0.weight", "mssm.g_a.weight"]
    if rdt_stream == "frames":
        names += ["rt_time.convs.0.weight", "dt_time.convs.0.weight"]
    if rdt_stream == "profiles":
        names += ["rt_time.level1.0.weight", "dt_time.level2.0.weight", "rt.enc2.3.weight"]
    for name in names:
        g = dict(model.named_parameters())[name].grad
        assert g is not None and g.abs().sum() > 0, name


ROOT_ATTENTION = {"root_points": True, "root_attention": True}


@pytest.mark.parametrize(
    "model_options",
    [
        *({"rdt_stream": s} for s in RDT_STREAMS),
        {"memory": "bounded"},
        {"rdt_stream": "profiles", "root_points": True},
        ROOT_ATTENTION,
        {**ROOT_ATTENTION, "root_features": True},
        {**ROOT_ATTENTION, "root_range": True, "range_first_m": 0.5, "range_step_m": 0.4},
        {**ROOT_ATTENTION, "root_range": True, "range_first_m": 0.5, "range_step_m": 0.4, "root_track": True},
        {"root_track": True, "pose_track": True, "pose_prior": True},
        {"root_track": True, "pose_track": True, "pose_track_points": 6},  # the track reads the near points
        # a calibrated decision: the offsets move the served class, not what the tracks read
        {
            "root_track": True,
            "pose_track": True,
            "pose_prior": True,
            "active_offset": 0.7,
            "action_offsets": (0.5, -0.3, 0),
        },
        {"point_rank_db_per_decade": 40.0},  # (the tiny stacks hold 64 points for 32 kept: the cap ranks)
    ],
)
def test_streaming_equals_the_batched_sequence(tiny_dataset, model_options):
    ds = Dataset(tiny_dataset)
    torch.manual_seed(1)
    cfg = tiny_config(**model_options)
    model = DRPModel(cfg)
    for p in model.modules():  # batch statistics that differ from 0 / 1, so folding them is tested
        if isinstance(p, torch.nn.BatchNorm1d | torch.nn.BatchNorm2d):
            torch.nn.init.uniform_(p.running_mean, -0.5, 0.5)
            torch.nn.init.uniform_(p.running_var, 0.5, 2.0)
    if model.pose_track is not None:  # a trained track's residual is not zero
        torch.nn.init.normal_(model.pose_track.residual.weight, std=0.3)
    model.eval()
    data = SplitTensors.for_model(ds, "test", model.cfg)
    ep = ds.episodes("test")[0]
    a = ds.load(ep)
    n = len(a["action"])
    with torch.no_grad():
        inputs, _ = data.batch(torch.arange(n)[None])
        batched = model(inputs)
        if model.track is not None:  # the served root: the learned track, else the hold
            track_root, track_sigma, _ = model.track(batched["root_m"], frame_evidence(batched))
            held, held_sigma = track_root[0].numpy(), track_sigma[0].numpy()
            if model.pose_track is not None:  # the served pose: the pose track's
                seen = points_seen(inputs["points"], inputs["points_mask"], track_root)
                p_class = class_probabilities(batched, cfg)
                network_pose = batched["pose_m"]
                batched["pose_m"], _ = model.pose_track.serve(network_pose, p_class, seen, track_root)
                assert (batched["pose_m"] - network_pose).abs().max() > 1e-3  # the track changes the pose
        else:
            held, held_sigma = hold_roots(
                batched["root_m"][0].numpy(), batched["root_sigma_m"][0].numpy(), np.zeros(n, int)
            )
    perceiver = Perceiver(model)
    for t in range(n):
        s = perceiver.step(a["rd"][t], a["points"][t], a["points_valid"][t], timestamp_s=t * 0.1)
        served = batched["active_logit"][0, t] + cfg.active_offset
        np.testing.assert_allclose(s.p_active, torch.sigmoid(served).item(), atol=1e-5)
        action_logits = batched["action_logits"][0, t] + torch.tensor(cfg.action_offsets or (0.0,) * 3)
        np.testing.assert_allclose(s.p_action, action_logits.softmax(-1).numpy(), atol=1e-5)
        np.testing.assert_allclose(s.root_m, held[t], atol=1e-5)
        np.testing.assert_allclose(s.root_sigma_m, held_sigma[t], atol=1e-5)
        np.testing.assert_allclose(s.joints_m - s.root_m, batched["pose_m"][0, t].numpy(), atol=1e-5)
    perceiver.reset()
    first = perceiver.step(a["rd"][0], a["points"][0], a["points_valid"][0])
    np.testing.assert_allclose(
        first.p_active, torch.sigmoid(batched["active_logit"][0, 0] + cfg.active_offset).item(), atol=1e-5
    )


@pytest.mark.skipif(shutil.which("g++") is None and shutil.which("c++") is None, reason="no C++ compiler")
def test_a_compiled_perceiver_serves_what_the_eager_one_does(tiny_dataset):
    """`compiled=True`: the network and its tracks compiled (once per model: a second perceiver
    shares the code), the same outputs as eager frame by frame, and an input the code was not made
    for runs eagerly instead of compiling again (no new graph)."""
    from torch._dynamo.utils import counters

    ds = Dataset(tiny_dataset)
    torch.manual_seed(1)
    model = DRPModel(tiny_config(root_track=True, pose_track=True, pose_track_points=6)).eval()
    torch.nn.init.normal_(model.pose_track.residual.weight, std=0.3)  # a pose track that moves the pose
    compiled, eager = Perceiver(model, compiled=True), Perceiver(model)
    graphs = counters["stats"]["unique_graphs"]
    assert compiled.compiled and not eager.compiled and graphs >= 2  # the first frame's and the others'
    shared = Perceiver(model, compiled=True)
    assert shared.compiled and shared.model is compiled.model
    a = ds.load(ds.episodes("test")[0])
    for t in range(len(a["action"])):
        valid = a["points_valid"][t] & (t % 7 != 3)  # now and then a frame without points
        frame = (a["rd"][t], a["points"][t], valid, 0.1 * t)
        c, e, s = compiled.step(*frame), eager.step(*frame), shared.step(*frame)
        for got in (c, s):
            assert got.valid == e.valid and got.reason == e.reason
            np.testing.assert_allclose(got.p_active, e.p_active, atol=1e-5)
            np.testing.assert_allclose(got.p_action, e.p_action, atol=1e-5)
            np.testing.assert_allclose(got.root_m, e.root_m, atol=1e-5)
            np.testing.assert_allclose(got.root_sigma_m, e.root_sigma_m, atol=1e-5)
            np.testing.assert_allclose(got.joints_m, e.joints_m, atol=1e-4)
    assert np.abs(c.joints_m - c.root_m).max() > 0.01  # (a pose, not zeros)
    compiled._min_points = 1  # a point stack of another size than the compiled code's
    other = compiled.step(a["rd"][0], a["points"][0], a["points_valid"][0], 0.0)
    assert counters["stats"]["unique_graphs"] == graphs and np.isfinite(other.root_m).all()


def test_streaming_flags_empty_and_corrupt_frames(tiny_dataset):
    ds = Dataset(tiny_dataset)
    model = DRPModel(tiny_config()).eval()
    a = ds.load(ds.episodes("test")[0])
    p = Perceiver(model)
    none = p.step(a["rd"][0], a["points"][0], np.zeros_like(a["points_valid"][0]))
    assert not none.valid and "no radar points" in none.reason and np.isfinite(none.root_m).all()
    ok = p.step(a["rd"][1], a["points"][1], a["points_valid"][1])
    assert ok.valid
    bad_rd = a["rd"][2].copy()
    bad_rd[0, 0] = np.nan
    bad = p.step(bad_rd, a["points"][2], a["points_valid"][2])
    assert not bad.valid and "non-finite" in bad.reason and np.isfinite(bad.p_action).all()


def test_localisation_attends_to_every_input_point_and_finds_a_planted_person():
    """p_att is a convex combination of the valid input points (not only the strongest centres):
    with the score favouring one cluster it lands there, wherever the strong clutter is."""
    import torch

    from mmhri.perception.drp import DRPConfig, DRPModel

    torch.manual_seed(0)
    m = DRPModel(DRPConfig(use_rdt=False, max_points=32, point_dim=8, feature_dim=8, knn=4)).eval()
    pts = torch.zeros(1, 1, 32, 6)
    mask = torch.zeros(1, 1, 32, dtype=torch.bool)
    pts[0, 0, :16, :3] = torch.tensor([0.3, 0.5, -0.2])  # strong clutter first (the robot's arm)
    pts[0, 0, 16:24, :3] = torch.tensor([-0.8, 2.6, 0.1])  # the person, weaker, later in the list
    pts[0, 0, :24, 4] = torch.cat([torch.zeros(16), torch.full((8,), -1.0)])
    mask[0, 0, :24] = True
    with torch.no_grad():
        where = m.encode_points(pts, mask).where
        w_all = where[0, 0, :3]
        lo, hi = pts[0, 0, :24, :3].min(0).values, pts[0, 0, :24, :3].max(0).values
        assert torch.all(w_all >= lo - 1e-5) and torch.all(w_all <= hi + 1e-5) and where[0, 0, 3] == 1
        last = m.where[-1]  # make the score a function of the point's own features only: favour x < 0
        x1 = m.rpc.per_point(pts[0], mask[0])
        sep = x1[0, 16] - x1[0, 0]
        m.where[0].weight.copy_(torch.eye(8)), m.where[0].bias.zero_()
        last.weight.copy_(50 * sep[None] / sep.norm() ** 2), last.bias.zero_()
        where = m.encode_points(pts, mask).where
    assert torch.allclose(where[0, 0, :3], torch.tensor([-0.8, 2.6, 0.1]), atol=0.05)


def test_person_pool_reads_valid_points_relative_to_the_person():
    """Each head is a convex combination of phi(feature, position relative to the person) over the
    valid points: masked points never count, one valid point gives phi of it, none gives zeros."""
    import torch

    from mmhri.perception.drp import PersonPool

    torch.manual_seed(0)
    pool = PersonPool(point_dim=4, heads=2, dim=3).eval()
    feat, rel = torch.randn(1, 6, 4), torch.randn(1, 6, 3)
    mask = torch.tensor([[True, True, True, False, False, False]])
    with torch.no_grad():
        out = pool(feat, rel, mask)
        assert out.shape == (1, 6)
        junk_f, junk_r = feat.clone(), rel.clone()
        junk_f[:, 3:], junk_r[:, 3:] = 1e3, -1e3
        torch.testing.assert_close(pool(junk_f, junk_r, mask), out)
        one = torch.tensor([[False, True, False, False, False, False]])
        phi = pool.phi(torch.cat([feat[:, 1], rel[:, 1]], -1))  # [1, dim]
        torch.testing.assert_close(pool(feat, rel, one), phi.repeat(1, 2))
        moved = rel.clone()
        moved[:, 1] += torch.tensor([0.0, 0.0, 0.5])  # the arm raised 50 cm: the pose input changes
        assert not torch.allclose(pool(feat, moved, one), phi.repeat(1, 2))
        assert torch.equal(pool(feat, rel, torch.zeros_like(mask)), torch.zeros(1, 6))


def test_training_batches_cut_windows_as_the_numpy_window_reader_does(tiny_dataset):
    """One convention for the windows: the batched tensors (training, evaluation) hold the RDT
    window and the 4-frame point stack the numpy reader (`data.loader.cut_window`) cuts, and the
    stack equals `dsp.pointcloud.stack_frames` (the streaming perceiver's)."""
    from mmhri.data.loader import cut_window
    from mmhri.perception.inputs import frame_floor_db, point_inputs, rdt_views

    ds = Dataset(tiny_dataset)
    data = SplitTensors(ds, "test", 32)
    second = data.episode_slices()[1][1].start  # windows of the second episode must not reach into the first
    a = ds.load(ds.episodes("test")[0])
    b = ds.load(ds.episodes("test")[1])
    for episode, offset in ((b, second), (a, 0)):
        for end in (0, 3, 19, 25):
            inputs, _ = data.batch(torch.tensor([[offset + end]]))
            w = cut_window(episode, end)
            rd = torch.from_numpy(w["rdt"].astype(np.float16))
            rt, dt = rdt_views(rd[None, None], frame_floor_db(rd)[None, None], data.doppler_pool)
            assert torch.equal(inputs["rt"], rt) and torch.equal(inputs["dt"], dt)
    for end in (0, 2, 7):
        inputs, _ = data.batch(torch.tensor([[end]]))
        w = cut_window(a, end)
        pts, mask = point_inputs(
            torch.from_numpy(w["points"])[None, None], torch.from_numpy(w["points_mask"])[None, None], 32
        )
        torch.testing.assert_close(inputs["points"], pts)
        assert torch.equal(inputs["points_mask"], mask)


def test_input_cap_ranked_by_range_keeps_a_far_persons_weaker_returns():
    """300 strong near returns (1 m, 60 dB) and 40 of a far person (4.5 m, 40 dB): by energy the
    256 kept are all near ones; with 40 dB a decade the far person's 40 + 26 dB outrank them and are
    all kept, their energy feature the measured one. Nothing cut: the ranking changes nothing."""
    from mmhri.perception.inputs import point_inputs

    def cloud(n, range_m, energy_db):
        p = torch.zeros(n, 6)
        p[:, 1], p[:, 4] = range_m, energy_db
        return p

    stack = torch.cat([cloud(300, 1.0, 60.0), cloud(40, 4.5, 40.0)])[None]
    mask = torch.ones(1, 340, dtype=torch.bool)
    by_energy, _ = point_inputs(stack, mask, 256)
    by_range, m = point_inputs(stack, mask, 256, rank_db_per_decade=40.0)
    assert (by_energy[0, :, 1] > 4).sum() == 0
    assert (by_range[0, :, 1] > 4).sum() == 40 and bool(m.all())
    assert torch.equal(by_range[0, by_range[0, :, 1] > 4, 4], by_energy.new_full((40,), -20.0 / 20.0))
    uncut = [point_inputs(stack[:, -100:], mask[:, -100:], 256, rank_db_per_decade=r) for r in (0.0, 40.0)]
    assert all(torch.equal(a, b) for a, b in zip(*uncut, strict=True))


def test_radial_frame_turns_a_facing_pose_to_the_same_one_wherever_the_person_stands():
    """A person facing the radar at azimuth φ has their right shoulder at +x' in the radial frame,
    whatever φ; the frame round-trips, leaves z alone, and a root at the radar reads as on +y."""
    import math

    import torch

    from mmhri.perception.person_frame import from_radial, to_radial

    for phi_deg in (-60.0, -15.0, 0.0, 30.0, 80.0):
        phi = math.radians(phi_deg)
        root = torch.tensor([2.0 * math.sin(phi), 2.0 * math.cos(phi), -0.3])
        # facing the radar: forward = −(sin φ, cos φ); the person's right = forward × z
        right = torch.tensor([-math.cos(phi), math.sin(phi), 0.0])
        pose = torch.stack([0.2 * right + torch.tensor([0.0, 0.0, 0.45]), torch.tensor([0.0, 0.0, 0.6])])
        radial = to_radial(pose, root)
        # seen from the radar the person's right is to the left (−x')
        torch.testing.assert_close(radial, torch.tensor([[-0.2, 0.0, 0.45], [0.0, 0.0, 0.6]]), atol=1e-6, rtol=0)
        torch.testing.assert_close(from_radial(radial, root), pose, atol=1e-6, rtol=0)
    v = torch.tensor([[0.1, 0.2, 0.3]])
    torch.testing.assert_close(to_radial(v, torch.tensor([0.05, 0.0, 0.0])), v)  # under MIN_RANGE_M: identity
    # bfloat16 inputs (autocast) are turned in float32: the answer is the float32 one of the same inputs
    root16, pose16 = torch.tensor([1.7, 2.3, -0.3], dtype=torch.bfloat16), pose.to(torch.bfloat16)
    turned = to_radial(pose16, root16)
    assert turned.dtype == torch.float32 and from_radial(pose16, root16).dtype == torch.float32
    torch.testing.assert_close(turned, to_radial(pose16.float(), root16.float()), atol=1e-7, rtol=0)


def test_radial_pose_is_the_heads_output_turned_by_the_estimated_root():
    """With the same weights, a radial-frame model's pose is the radar-frame model's (the head's raw
    output) turned from the radial frame of the model's own root; the root is unchanged. (Without
    the person pooling, which in a radial model also reads the points' offsets in that frame.)"""
    import torch

    from mmhri.perception.drp import DRPConfig, DRPModel
    from mmhri.perception.person_frame import from_radial

    torch.manual_seed(0)
    cfg = DRPConfig(
        use_rdt=False, max_points=32, point_dim=8, feature_dim=8, knn=4, pose_frame="radial", pose_points=False
    )
    radial = DRPModel(cfg).eval()
    raw = DRPModel(DRPConfig(**{**cfg.as_dict(), "pose_frame": "radar"})).eval()
    raw.load_state_dict(radial.state_dict())
    pts = torch.zeros(1, 2, 32, 6)
    pts[..., :3] = torch.randn(1, 2, 32, 3) * 0.3 + torch.tensor([1.5, 2.0, 0.0])  # ~37° to the right
    pts[..., 3:] = torch.randn(1, 2, 32, 3)
    batch = {"points": pts, "points_mask": torch.ones(1, 2, 32, dtype=torch.bool)}
    with torch.no_grad():
        out, out_raw = radial(batch), raw(batch)
    torch.testing.assert_close(out["root_m"], out_raw["root_m"])
    torch.testing.assert_close(out["pose_m"], from_radial(out_raw["pose_m"], out["root_m"]))
    assert (out["pose_m"] - out_raw["pose_m"]).abs().max() > 1e-3  # the turn is not the identity here


def test_root_offset_from_the_points_is_turned_by_the_attentions_azimuth():
    """`root_points`: the root is p_att plus the root head's output read in p_att's radial frame —
    a head that always says "0.2 m further out" puts the root 0.2 m beyond p_att along the
    radar-to-p_att direction, wherever p_att is; the pooling of the points around p_att reaches it."""
    import torch

    from mmhri.perception.drp import DRPConfig, DRPModel

    torch.manual_seed(0)
    m = DRPModel(DRPConfig(use_rdt=False, max_points=32, point_dim=8, feature_dim=8, knn=4, root_points=True)).eval()
    last = m.root_head[-1]
    with torch.no_grad():
        last.weight.zero_(), last.bias.copy_(torch.tensor([0.0, 0.2, 0.05]))
    for centre in ([1.5, 2.0, 0.0], [-2.0, 0.7, 0.3]):
        pts = torch.zeros(1, 1, 32, 6)
        pts[..., :3] = torch.randn(1, 1, 32, 3) * 0.2 + torch.tensor(centre)
        batch = {"points": pts, "points_mask": torch.ones(1, 1, 32, dtype=torch.bool)}
        with torch.no_grad():
            out, codes = m(batch), m.encode_points(pts, batch["points_mask"])
        assert codes.where is not None and codes.around_root is not None
        p_att = codes.where[0, 0, :3]
        radial = torch.cat([p_att[:2] / p_att[:2].norm(), torch.zeros(1)])
        torch.testing.assert_close(out["root_m"][0, 0], p_att + 0.2 * radial + torch.tensor([0, 0, 0.05]))
        x = codes.around_root
        assert x.shape == (1, 1, m.root_pool.out_dim) and x.abs().sum() > 0


def test_root_attention_anchors_the_root_on_its_own_points():
    """`root_attention`: the root is offset from its own attention's position, not p_att's — with
    a flat score the anchor is the mean of the valid points (masked ones never count), the root
    lies 0.2 m beyond it along the radar-to-anchor direction, and a changed point attention
    (`where`, which feeds the memory) moves p_att but not the root's anchor."""
    import torch

    from mmhri.perception.drp import DRPConfig, DRPModel

    torch.manual_seed(0)
    small = dict(use_rdt=False, max_points=32, point_dim=8, feature_dim=8, knn=4)
    cfg = DRPConfig(**small, root_points=True, root_attention=True)
    with pytest.raises(InvalidConfig, match="invalid root_attention = True"):  # it anchors the root's pooling
        DRPConfig(**small, root_attention=True)
    m = DRPModel(cfg).eval()
    assert m.root_where is not None
    with torch.no_grad():
        m.root_where[-1].weight.zero_(), m.root_where[-1].bias.zero_()  # every valid point weighs the same
        m.root_head[-1].weight.zero_(), m.root_head[-1].bias.copy_(torch.tensor([0.0, 0.2, 0.0]))
    pts = torch.zeros(1, 1, 32, 6)
    pts[..., :3] = torch.randn(1, 1, 32, 3) * 0.3 + torch.tensor([-1.0, 2.5, 0.2])
    mask = torch.ones(1, 1, 32, dtype=torch.bool)
    mask[..., 24:] = False
    pts[..., 24:, :3] = 50.0  # far away and masked: must not pull the anchor
    batch = {"points": pts, "points_mask": mask}
    with torch.no_grad():
        out, codes = m(batch), m.encode_points(pts, mask)
        anchor = pts[0, 0, :24, :3].mean(0)
        assert codes.root_anchor is not None and codes.where is not None
        torch.testing.assert_close(codes.root_anchor[0, 0], torch.cat([anchor, torch.ones(1)]))
        radial = torch.cat([anchor[:2] / anchor[:2].norm(), torch.zeros(1)])
        torch.testing.assert_close(out["root_m"][0, 0], anchor + 0.2 * radial)
        torch.testing.assert_close(out["root_anchor"], codes.root_anchor)
        for p in m.where.parameters():
            p.add_(torch.randn_like(p))
        moved = m.encode_points(pts, mask)
        assert moved.where is not None and (moved.where - codes.where).abs().max() > 1e-3
        torch.testing.assert_close(m(batch)["root_m"], out["root_m"])


def test_rt_range_readout_finds_the_peak_range_and_keeps_a_stopped_person():
    """`root_range`: a readout that scores a range bin by the RT map's first channel in the newest
    frame lands on that bin (range = first + step · bin, how sure ~ 1); one that scores by the
    window's maximum finds a person who moved only at the window's start; a flat score gives the
    middle of the axis, sure = 1 / bins. The model reports it and refuses it without the window
    stream or the range axis."""
    from mmhri.perception.drp import RangeReadout

    bins, frames, c = 20, 6, 2
    read = RangeReadout(c, hidden=1).eval()
    first, second = read.score[0], read.score[2]
    rt_map = torch.zeros(2, c, bins, frames)
    rt_map[0, 0, 13, -1] = 1.0  # moving at bin 13 now
    rt_map[1, 0, 4, 0] = 1.0  # moved at bin 4 two seconds ago, still since
    with torch.no_grad():
        for p in read.parameters():
            p.zero_()
        second.weight[0, 0, 2] = 60.0  # centre tap: score = 60 x hidden channel 0
        first.weight[0, 0, 2] = 1.0  # input channel 0: the newest frame's channel 0
        bin_, sure = read(rt_map)
        torch.testing.assert_close(bin_[0], torch.tensor(13.0), atol=1e-3, rtol=0)
        assert sure[0] > 0.99
        first.weight.zero_()
        first.weight[0, c, 2] = 1.0  # input channel c: the window's maximum of channel 0
        bin_, _ = read(rt_map)
        torch.testing.assert_close(bin_[1], torch.tensor(4.0), atol=1e-3, rtol=0)
        second.weight.zero_()
        bin_, sure = read(rt_map)
        torch.testing.assert_close(bin_, torch.full((2,), (bins - 1) / 2))
        torch.testing.assert_close(sure, torch.full((2,), 1 / bins))
    cfg = tiny_config(root_range=True, range_first_m=0.5, range_step_m=0.4)
    m = DRPModel(cfg).eval()
    assert m.range_read is not None
    with torch.no_grad():
        for p in m.range_read.parameters():
            p.zero_()
        batch = {
            "rt": torch.randn(1, 3, cfg.doppler_bins, cfg.range_bins, cfg.rdt_frames),
            "dt": torch.randn(1, 3, cfg.range_bins, cfg.doppler_bins, cfg.rdt_frames),
            "points": torch.randn(1, 3, 16, 6),
            "points_mask": torch.ones(1, 3, 16, dtype=torch.bool),
        }
        out = m(batch)
    torch.testing.assert_close(out["root_range_m"], torch.full((1, 3), 0.5 + 0.4 * (cfg.range_bins - 1) / 2))
    with pytest.raises(InvalidConfig, match="invalid root_range = True"):
        tiny_config(root_range=True, range_step_m=0.4, rdt_stream="frames")
    with pytest.raises(InvalidConfig, match="invalid range_step_m = 0.0"):
        tiny_config(root_range=True)
