"""A benchmark on any dataset: train methods on one named split, score them on others.

Every method trains through what `mmhri train --method` runs and is scored through what `mmhri
evaluate` runs (`evaluate_checkpoint`), so a bench result is a checkpoint anyone can re-score.
Resumable per method and per epoch: a rerun with the same options keeps finished methods and
scores (`bench.json`) and continues a DRP model, a window classifier or PT + AGCN's pose stage
after its last finished epoch. The RadHAR benchmark is one preset (`RADHAR_PRESET`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path

from mmhri.data.format import Dataset
from mmhri.errors import MmhriError
from mmhri.perception.bench import write_json
from mmhri.perception.checkpoint import NEW_MODEL_FIELDS, check_same_training
from mmhri.perception.evaluate import evaluate_checkpoint
from mmhri.perception.pt_agcn import KIND as PT_AGCN
from mmhri.perception.pt_agcn import train_pt_agcn
from mmhri.perception.train import METHODS as DRP_METHODS
from mmhri.perception.train import TrainConfig, same_train_config, train_resumable
from mmhri.perception.window_methods import WINDOW_METHODS, train_window_method

BENCH_METHODS = (*WINDOW_METHODS, *DRP_METHODS, PT_AGCN)
RADHAR_PUBLISHED_ACC = 0.9047  # Singh et al., mmNets 2019, their TD-CNN + BiLSTM, 60-frame windows
# The preset's learning rate per method (`bench radhar` without --lr). RadHAR's network: Adam at
# 1e-3 (Singh et al.'s code; 30 epochs over windows that slide by 10 frames at 30 frames/s, about
# as many windows as 10 epochs over a window per frame at 10 frames/s). The RPC stream + MSSM:
# 1e-3 as well — at the paper's 1e-4 (its recipe on the simulated worlds) it reached 66.5 % on
# RadHAR test after 10 epochs, at 1e-3 96.0 % (seed 0; docs/results.md, "Real radar data: RadHAR").
RADHAR_PRESET = {
    "train_split": "train",
    "test_splits": ["test"],
    "methods": ["radhar", "rpc-mssm"],
    "lr": {"radhar": 1e-3, "rpc-mssm": 1e-3},
}


def train_method(
    ds: Dataset,
    split: str,
    ck: Path,
    method: str,
    tc: TrainConfig,
    log: Callable[[str], None],
    model_overrides: dict | None = None,
) -> None:
    """Train `method` into `ck` as `mmhri train` does, continuing where an earlier run stopped.
    `model_overrides`: DRP model-config fields (e.g. {"memory": "bounded"}), checked on a rerun."""
    want = {**NEW_MODEL_FIELDS, **(model_overrides or {})}  # a new model's, but for the overrides
    check_same_training(ck, tc, extendable=method in DRP_METHODS, model=want if method in DRP_METHODS else None)
    done = (ck / "config.json").exists()
    if method in WINDOW_METHODS:
        if not done:  # continues after its last finished epoch when interrupted
            train_window_method(ds.root, split, ck, method, tc, log=log)
        return
    if method == PT_AGCN:
        if not done:  # its pose stage continues from its last finished epoch
            train_pt_agcn(ds.root, split, ck, tc, log=log)
        return

    def on_step(epoch: int, step: int, stats: dict) -> None:
        if step + 1 == stats["n_steps"]:
            losses = " ".join(f"{k} {v:.3f}" for k, v in stats.items() if k != "n_steps")
            log(f"{method}: epoch {epoch + 1}/{tc.epochs} {losses}")

    train_resumable(ds.root, split, ck, method, tc, on_step=on_step, model_overrides=model_overrides)


def run_bench(
    data_dir: str | Path,
    out_dir: str | Path,
    train_split: str,
    test_splits: list[str],
    methods: list[str],
    tc: TrainConfig,
    log: Callable[[str], None] = print,
    lr_by_method: dict[str, float] | None = None,
    model_overrides: dict | None = None,
) -> dict:
    """Train each of `methods` on `train_split`, score it on every test split; bench.json and
    bench.md in `out_dir` (the checkpoints in `out_dir/METHOD`). `lr_by_method`: a method's own
    learning rate in place of `tc.lr` (e.g. `RADHAR_PRESET["lr"]`). `model_overrides`: model-config fields
    for the DRP methods (e.g. {"memory": "bounded"}), part of their recipe."""
    ds = Dataset(data_dir)
    unknown = [m for m in methods if m not in BENCH_METHODS]
    if unknown:
        raise MmhriError(f"methods {unknown} unknown (known: {', '.join(BENCH_METHODS)})")
    for split in (train_split, *test_splits):
        ds.episodes(split)  # a missing split is one clear error, before any training
    if not ds.manifest.get("range_m"):
        needs_rd = [m for m in methods if m == "waveman" or (m in DRP_METHODS and DRP_METHODS[m].get("use_rdt", True))]
        if needs_rd:
            raise MmhriError(f"{ds.root}: point clouds only (no RD maps); {', '.join(needs_rd)} need RD maps")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    recipes = {m: replace(tc, lr=(lr_by_method or {}).get(m, tc.lr)) for m in methods}
    overrides = {m: model_overrides if m in DRP_METHODS and model_overrides else None for m in methods}
    recorded = {m: {**asdict(r), **({"model": overrides[m]} if overrides[m] else {})} for m, r in recipes.items()}
    config = {"data": ds.root.name, "train_split": train_split, "recipes": recorded}
    results: dict = {"config": config, "classes": ds.classes, "methods": {}}
    path = out_dir / "bench.json"
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except json.JSONDecodeError:
            old = {}
        old_cfg = old.get("config", {})
        if {k: old_cfg.get(k) for k in ("data", "train_split")} == {"data": ds.root.name, "train_split": train_split}:
            for m, r in old.get("methods", {}).items():  # the same training: keep what was scored
                was = old_cfg.get("recipes", {}).get(m)
                if m in recipes and was is not None and same_train_config(was, recorded[m]):
                    results["methods"][m] = r
    for method in methods:
        res = results["methods"].setdefault(method, {})
        ck = out_dir / method
        t0 = time.perf_counter()
        train_method(ds, train_split, ck, method, recipes[method], log, overrides[method])
        res["train_seconds"] = res.get("train_seconds", 0.0) + round(time.perf_counter() - t0, 1)
        for split in test_splits:
            if split in res:
                continue
            metrics, cm, _ = evaluate_checkpoint(ck, ds, split)
            res[split] = {**metrics, "confusion": cm.tolist()}
            log(f"{method} on {split}: ACC {metrics['ACC']:.3f}")
            write_json(path, results)
        write_json(path, results)
    (out_dir / "bench.md").write_text(markdown(results, methods, test_splits))
    return results


def markdown(results: dict, methods: list[str], test_splits: list[str]) -> str:
    """ACC and per-class recall per method and test split (%), then each confusion matrix."""
    classes = results["classes"]
    cfg = results["config"]
    recipes = ", ".join(
        f"{m}: {r['epochs']} epochs, lr {r['lr']:g}, batch {r['batch_frames']}, seed {r['seed']}"
        + "".join(f", {k} {v}" for k, v in r.get("model", {}).items())
        for m, r in cfg["recipes"].items()
    )
    lines = [
        f"Trained on `{cfg['train_split']}` of `{cfg['data']}` ({recipes}).",
        "",
        "| method | test split | ACC | " + " | ".join(f"recall {c}" for c in classes) + " |",
        "|---|---|---|" + "---|" * len(classes),
    ]
    for m in methods:
        for split in test_splits:
            r = results["methods"].get(m, {}).get(split)
            if r is None:
                continue
            recall = [r.get(f"recall_{k}") for k in range(len(classes))]
            cells = ["–" if v is None else f"{100 * v:.1f}" for v in recall]
            lines.append(f"| {m} | {split} | {100 * r['ACC']:.1f} | " + " | ".join(cells) + " |")
    for m in methods:
        for split in test_splits:
            r = results["methods"].get(m, {}).get(split)
            if r is None:
                continue
            lines += ["", f"{m} on {split}, frames (rows: true class, columns: predicted):", ""]
            lines += ["| true \\ predicted | " + " | ".join(classes) + " |", "|---|" + "---|" * len(classes)]
            lines += [
                f"| {c} | " + " | ".join(map(str, row)) + " |" for c, row in zip(classes, r["confusion"], strict=True)
            ]
    return "\n".join(lines) + "\n"
