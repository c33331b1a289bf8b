"""The Table I benchmark: every method trained under one protocol, evaluated on every test split.

Protocols (`PROTOCOLS`): "paper" — train on the clear office only (`clear_train`), as the paper
does; "randomised" — train on the clear office and the randomised training worlds
(`clear_train+random_train`, made by `mmhri data generate --preset randomised --extend`). Both
are judged on the same test worlds, none of which any protocol trains in. A run is resumable:
finished methods are kept from `table1.json`, and a method stopped part-way continues after its
last finished epoch (DRP models from their checkpoint, the window classifiers from their
`train_state.pt`). Every method but the RGB reference leaves a checkpoint in `OUT/<method>` that
`mmhri evaluate` scores on any other dataset's splits (more test episodes: `--scale 5`).

HPE on Clear (MPJPE, TE) for the methods that estimate pose; HAR per condition (Clear,
Occlusion, Cross-Env: ACC, FPR, Static-F1, jitter) and the generalisation splits (unseen
subjects, unseen clutter). Methods:

| name | what |
|---|---|
| radhar | voxel grids + time-distributed 3D CNN + BiLSTM (point cloud) |
| waveman | Range-Time view + CNN with channel attention (RDT) |
| pt-agcn | per-frame pose from a Point Transformer, then AGCN over the skeleton sequence |
| drp-fusion | DRP without memory |
| drp-mssm | DRP with the MSSM |
| rgb-agcn | reference: camera skeleton (true joints + 3 cm noise) + AGCN, only where the person is visible |

Ablations (`ABLATIONS`, only when named): DRP + MSSM without its point stream (`drp-rdt`: the two
U-Nets and the heads) and without its RDT stream (`rpc-mssm`: the Point Transformer and the MSSM),
the same recipe, to show which stream carries what a protocol teaches.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from mmhri.cluster import keep_freed_memory
from mmhri.data.format import Dataset
from mmhri.errors import MmhriError
from mmhri.labels import static_class
from mmhri.perception.baselines import AGCN, camera_joints, window_inputs
from mmhri.perception.checkpoint import load_checkpoint
from mmhri.perception.data import SplitTensors
from mmhri.perception.evaluate import metrics_from_predictions, predict_split
from mmhri.perception.metrics import classification
from mmhri.perception.train import TrainConfig, same_train_config

PROTOCOLS = {"paper": "clear_train", "randomised": "clear_train+random_train"}
CONDITIONS = {"Clear": "clear_test", "Occlusion": "occlusion_test", "Cross-Env": "cross_env_test"}
GENERALISATION = {"Unseen subjects": "unseen_subject_test", "Unseen clutter": "unseen_clutter_test"}
METHODS = ("radhar", "waveman", "pt-agcn", "drp-fusion", "drp-mssm", "rgb-agcn")
ABLATIONS = ("drp-rdt", "rpc-mssm")  # DRP + MSSM without one stream: which one carries a protocol (`--methods`)
DRP_ROWS = ("drp-fusion", "drp-mssm", *ABLATIONS)  # trained as `mmhri train --method` does, scored by `predict_split`
LABELS = {
    "radhar": "RadHAR (RPC)",
    "waveman": "WaveMan-style (RT)",
    "pt-agcn": "PointTransformer + AGCN (RPC)",
    "drp-fusion": "DRP Fusion",
    "drp-mssm": "DRP Fusion + MSSM",
    "rgb-agcn": "RGB + AGCN (reference)",
    "drp-rdt": "DRP, U-Nets only (ablation)",
    "rpc-mssm": "DRP, points + MSSM only (ablation)",
}


def _visible_frames(ds: Dataset, data: SplitTensors) -> np.ndarray:
    """Frames where a camera would see the person (`data.generate.camera_visible`)."""
    from mmhri.data.generate import camera_visible

    return np.concatenate([np.full(sl.stop - sl.start, camera_visible(ds, ep)) for ep, sl in data.episode_slices()])


def train_window_classifier(
    kind: str,
    net: torch.nn.Module,
    data: SplitTensors,
    tc: TrainConfig,
    joints: torch.Tensor | None = None,
    usable: np.ndarray | None = None,
    log: Callable[[str], None] = print,
    state_path: Path | None = None,
) -> torch.nn.Module:
    """Train a window classifier. `state_path`: after every epoch the weights, the optimiser and
    both random generators are saved there, and a run that finds the file continues after its
    last finished epoch (with the same weights an uninterrupted run would have)."""
    keep_freed_memory()
    torch.manual_seed(tc.seed)
    rng = np.random.default_rng(tc.seed)
    opt = torch.optim.AdamW(net.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    frames = np.flatnonzero(usable) if usable is not None else np.arange(data.n_frames)
    start = 0
    if state_path is not None and state_path.exists():
        state = torch.load(state_path, weights_only=True)
        kept = {**asdict(tc), **state.get("train", {}), "epochs": tc.epochs}  # more epochs: a run extended
        if kept != asdict(tc):  # (a state from before the settings were kept is taken as it is)
            raise MmhriError(f"{state_path}: a run with other settings stopped here; rerun with them or use another -o")
        net.load_state_dict(state["net"])
        opt.load_state_dict(state["opt"])
        rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        start = int(state["epochs_done"])
        log(f"  {kind}: continuing after epoch {start}/{tc.epochs}")
    for epoch in range(start, tc.epochs):
        net.train()
        order = rng.permutation(frames)
        steps = len(order) // tc.batch_frames
        if tc.max_steps_per_epoch:
            steps = min(steps, tc.max_steps_per_epoch)
        run = None
        for s in range(steps):
            f = torch.as_tensor(order[s * tc.batch_frames : (s + 1) * tc.batch_frames])
            loss = F.cross_entropy(net(window_inputs(kind, data, f, joints)), data.action[f])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            run = loss.item() if run is None else 0.9 * run + 0.1 * loss.item()
        log(f"  {kind} epoch {epoch + 1}/{tc.epochs}: loss {run:.3f}")
        if state_path is not None:
            state = {
                "net": net.state_dict(),
                "opt": opt.state_dict(),
                "rng": rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(),
                "epochs_done": epoch + 1,
                "train": asdict(tc),
            }
            tmp = state_path.with_suffix(".tmp")
            torch.save(state, tmp)
            tmp.replace(state_path)
    return net.eval()


@torch.no_grad()
def predict_windows(
    kind: str, net: torch.nn.Module, data: SplitTensors, joints: torch.Tensor | None = None, batch: int = 256
) -> np.ndarray:
    preds = []
    for lo in range(0, data.n_frames, batch):
        f = torch.arange(lo, min(lo + batch, data.n_frames))
        preds.append(net(window_inputs(kind, data, f, joints)).argmax(-1).numpy())
    return np.concatenate(preds)


def run_table1(
    data_dir: str | Path,
    out_dir: str | Path,
    tc: TrainConfig,
    methods=METHODS,
    log: Callable[[str], None] = print,
    protocol: str = "paper",
    parallel: int = 1,
    ray_address: str | None = None,
) -> dict:
    """Train and evaluate `methods`; `parallel` > 1 (or a `ray_address`): the methods as Ray tasks
    (each with an equal share of the CPUs, one GPU each where the cluster has them), results
    saved as each finishes. Resumable either way: finished methods are kept from table1.json."""
    ds = Dataset(data_dir)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    train_split = PROTOCOLS[protocol]
    ds.episodes(train_split)  # a missing split is one clear error
    results: dict = {
        "config": {"data": ds.root.name, "protocol": protocol, "train_split": train_split, **tc.__dict__},
        "methods": {},
    }
    previous = out_dir / "table1.json"
    if previous.exists():  # resume: keep the methods finished under the same configuration
        try:
            old = json.loads(previous.read_text())
        except json.JSONDecodeError:
            old = {}
        if same_train_config(old.get("config", {}), results["config"]):
            results["methods"] = {m: r for m, r in old.get("methods", {}).items() if m in methods}
    t_all = time.perf_counter()
    todo = []
    for method in methods:
        if method in results["methods"]:
            log(f"{LABELS[method]}: kept from {previous}")
        else:
            todo.append(method)

    def finished(method: str, res: dict) -> None:
        results["methods"][method] = res
        log(
            f"{LABELS[method]} done in {res['seconds']:.0f} s: "
            + ", ".join(
                f"{s} ACC {r.get('ACC', float('nan')):.3f}"
                for s, r in res.items()
                if isinstance(r, dict) and "ACC" in r
            )
        )
        write_json(previous, results)

    if (parallel > 1 or ray_address) and len(todo) > 1:
        _run_on_ray(todo, ds.root, out_dir, tc, train_split, parallel, ray_address, finished, log)
    else:
        cache: dict[str, SplitTensors] = {}
        for method in todo:
            finished(method, run_method(method, ds, out_dir, tc, train_split, log, cache))
    results["seconds"] = round(time.perf_counter() - t_all, 1)
    write_json(previous, results)
    (out_dir / "table1.md").write_text(markdown(results))
    return results


def write_json(path: Path, doc: dict) -> None:
    """`doc` as `path`, replaced in one rename (a killed run never leaves half a file)."""
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=1))
    tmp.replace(path)


def _run_on_ray(
    todo: list[str],
    data_dir: Path,
    out_dir: Path,
    tc: TrainConfig,
    train_split: str,
    parallel: int,
    address: str | None,
    finished: Callable[[str, dict], None],
    log: Callable[[str], None],
) -> None:
    """The methods as Ray tasks; the checkpoints go to `out_dir`, which every worker must reach
    (one machine, or a shared filesystem on a cluster)."""
    from mmhri.cluster import ray_session

    with ray_session(parallel, address) as ray:
        res = ray.cluster_resources()
        cpus = max(1, int(res.get("CPU", parallel)) // len(todo))
        gpus = 1 if res.get("GPU", 0) >= len(todo) else 0
        task = ray.remote(num_cpus=cpus, num_gpus=gpus, max_retries=0)(_method_task)
        log(f"{len(todo)} methods as Ray tasks, {cpus} CPU{'s' if cpus > 1 else ''}{' + 1 GPU' if gpus else ''} each")
        pending = {task.remote(m, str(data_dir), str(out_dir), tc, train_split, cpus): m for m in todo}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                method = pending.pop(ref)
                finished(method, ray.get(ref))


def _method_task(method: str, data_dir: str, out_dir: str, tc: TrainConfig, train_split: str, threads: int) -> dict:
    torch.set_num_threads(threads)
    return run_method(method, Dataset(data_dir), Path(out_dir), tc, train_split, lambda s: None, {})


def run_method(
    method: str,
    ds: Dataset,
    out_dir: Path,
    tc: TrainConfig,
    train_split: str,
    log: Callable[[str], None] = print,
    cache: dict[str, SplitTensors] | None = None,
) -> dict:
    """Train one method of Table I on `train_split` and evaluate it on every test split present."""
    from mmhri.perception.split_bench import train_method  # every checkpoint method trains as in `mmhri bench run`

    splits = [s for s in list(CONDITIONS.values()) + list(GENERALISATION.values()) if s in ds.splits]
    cache = {} if cache is None else cache

    def tensors(split: str) -> SplitTensors:
        if split not in cache:
            cache[split] = SplitTensors(ds, split)
        return cache[split]

    t0 = time.perf_counter()
    log(f"{LABELS[method]}: training on {train_split}")
    torch.manual_seed(tc.seed)  # every network starts from the same weights whatever ran before it in the process
    res: dict = {}
    if method in DRP_ROWS:
        ck = out_dir / method
        train_method(ds, train_split, ck, method, tc, log)
        model, _ = load_checkpoint(ck)
        for split in splits:
            res[split] = metrics_from_predictions(predict_split(model, ds, split), model.cfg.static_class)
    elif method == "pt-agcn":  # the one checkpoint `mmhri train --method pt-agcn` writes
        from mmhri.perception.evaluate import evaluate_checkpoint

        ck = out_dir / "pt-agcn"
        train_method(ds, train_split, ck, method, tc, log)
        for split in splits:
            res[split] = evaluate_checkpoint(ck, ds, split)[0]
    elif method == "rgb-agcn":
        tr = tensors(train_split)
        visible = _visible_frames(ds, tr)
        j_train, _ = camera_joints(tr, visible, tc.seed)
        state = out_dir / method / "train_state.pt"  # continued per epoch; its results are table1.json's
        state.parent.mkdir(parents=True, exist_ok=True)
        net = train_window_classifier(
            "agcn", AGCN(len(ds.classes)), tr, tc, joints=j_train, usable=visible, log=log, state_path=state
        )
        for split in splits:
            data = tensors(split)
            vis = _visible_frames(ds, data)
            if not vis.any():
                res[split] = {"valid": False, "note": "person hidden by the curtain: no camera output"}
                continue
            j, _ = camera_joints(data, vis, tc.seed + 1)
            pred = predict_windows("agcn", net, data, j)
            res[split] = {**classification(data.action.numpy()[vis], pred[vis]), "frames": int(vis.sum())}
    else:  # the window classifiers, as `mmhri train --method radhar|waveman` trains them: one checkpoint each
        from mmhri.perception.window_methods import load_window_method, predict_window_method

        ck = out_dir / method
        train_method(ds, train_split, ck, method, tc, log)
        net, meta = load_window_method(ck)
        for split in splits:
            pred = predict_window_method(net, meta, ds, split, data=tensors(split))
            res[split] = metrics_from_predictions(pred, static_class(ds.classes))
    res["seconds"] = round(time.perf_counter() - t0, 1)
    return res


def _fmt(r: dict, key: str, pct: bool = True) -> str:
    if not r or not r.get("valid", True):
        return "n/a"
    v = r.get(key)
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return "–"
    return f"{100 * v:.1f}" if pct else f"{v:.1f}"


def markdown(results: dict) -> str:
    m = results["methods"]
    lines = [
        "| method | HPE Clear MPJPE (cm) | TE (cm) | "
        + " | ".join(f"{c} ACC | {c} FPR | {c} Static-F1 | {c} jitter (cm)" for c in CONDITIONS)
        + " |",
        "|---|---|---|" + "---|" * (4 * len(CONDITIONS)),
    ]
    for name, res in m.items():
        clear = res.get(CONDITIONS["Clear"], {})
        row = [LABELS[name], _fmt(clear, "MPJPE_cm", False), _fmt(clear, "TE_cm", False)]
        for split in CONDITIONS.values():
            r = res.get(split, {})
            row += [_fmt(r, "ACC"), _fmt(r, "FPR"), _fmt(r, "Static-F1"), _fmt(r, "jitter_cm", False)]
        lines.append("| " + " | ".join(row) + " |")
    lines += [
        "",
        "| method | " + " | ".join(f"{g} ACC | {g} FPR" for g in GENERALISATION) + " |",
        "|---|" + "---|" * (2 * len(GENERALISATION)),
    ]
    for name, res in m.items():
        row = [LABELS[name]]
        for split in GENERALISATION.values():
            r = res.get(split, {})
            row += [_fmt(r, "ACC"), _fmt(r, "FPR")]
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "ACC, FPR, Static-F1 in %; n/a: no valid output (the camera cannot see behind the curtain)."]
    return "\n".join(lines) + "\n"
