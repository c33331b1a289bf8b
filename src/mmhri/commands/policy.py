"""`mmhri policy`: the learned policy — trained from LeRobot demonstrations, then DAgger rounds."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Annotated

import typer

from mmhri.commands._common import err, progress, scene_list
from mmhri.errors import MmhriError

app = typer.Typer(help="The learned visuomotor policy.", no_args_is_help=True, rich_markup_mode=None)

DEFAULT_DAGGER_SCENES = "office,office-curtain,ward-curtain"


def _success(scores: list[dict]) -> dict[str, float]:
    """Share of trials (%) where each subtask succeeded (true human state: the trials' MA column)."""
    from mmhri.robot.trials import table

    return {st: round(row["MA"], 1) for st, row in table({"gt": scores}).items() if row.get("MA") is not None}


@app.command("train")
def train_cmd(
    data: Annotated[str, typer.Option(help="LeRobot demonstration datasets (comma-separated directories)")],
    out_dir: Annotated[Path, typer.Option("-o", "--out-dir", help="checkpoint directory (resumed if it exists)")],
    epochs: Annotated[int, typer.Option(help="epochs of behaviour cloning on the demonstrations")] = 12,
    lr: Annotated[float, typer.Option(help="peak learning rate (AdamW, cosine)")] = 1e-3,
    batch: Annotated[int, typer.Option(help="samples per step")] = 128,
    stride: Annotated[int, typer.Option(help="use every k-th demonstration frame (50 Hz frames are near-copies)")] = 2,
    seed: Annotated[int, typer.Option(help="seed of the network, the batches and the DAgger trials")] = 0,
    dagger_rounds: Annotated[int, typer.Option(help="DAgger rounds after cloning (0: cloning only)")] = 0,
    dagger_episodes: Annotated[int, typer.Option(help="trials per scene in each DAgger round")] = 6,
    dagger_epochs: Annotated[int, typer.Option(help="epochs on demonstrations + DAgger samples per round")] = 4,
    dagger_scenes: Annotated[str, typer.Option(help="scenes of the DAgger trials")] = DEFAULT_DAGGER_SCENES,
    dagger_human: Annotated[
        str, typer.Option(help="what makes the DAgger trials' instructions: truth | radar (the shipped perception)")
    ] = "truth",
    workers: Annotated[int, typer.Option(help="processes for the DAgger trials (0: all cores)")] = 0,
    threads: Annotated[int, typer.Option(help="torch threads for training (0: all cores)")] = 0,
    init: Annotated[
        Path | None, typer.Option(help="start from this policy checkpoint's weights (fine-tuning), not fresh ones")
    ] = None,
) -> None:
    """Clone the scripted expert's action chunks from demonstrations (cameras, joint state,
    instruction text -> 20 x 14 joint targets), then let the policy drive in simulation and add
    the expert's labels of the states it reached (DAgger). Every stage is resumable: run the same
    command again after an interruption."""
    import torch

    from mmhri.policy.learned import load_policy_net
    from mmhri.policy.learned_train import Samples, TrainOptions, demo_samples, new_net
    from mmhri.robot.table2 import trial_specs

    roots = [Path(d.strip()) for d in data.split(",") if d.strip()]
    if not roots:
        raise MmhriError("--data: give at least one LeRobot dataset directory")
    for r in roots:
        if not (r / "meta/info.json").is_file():
            raise MmhriError(f"--data {r}: not a LeRobot dataset (no meta/info.json)")
    for name, v in (("epochs", epochs), ("batch", batch), ("stride", stride), ("dagger-episodes", dagger_episodes)):
        if v < 1:
            raise MmhriError(f"--{name} must be >= 1, got {v}")
    if dagger_rounds < 0 or dagger_epochs < 1 or not lr > 0:
        raise MmhriError("--dagger-rounds must be >= 0, --dagger-epochs >= 1 and --lr > 0")
    if dagger_human not in ("truth", "radar"):
        raise MmhriError(f"--dagger-human must be truth or radar, got {dagger_human!r}")
    scenes = scene_list(dagger_scenes, "--dagger-scenes")
    if out_dir.exists() and not out_dir.is_dir():
        raise MmhriError(f"-o {out_dir}: exists and is not a directory")
    torch.set_num_threads(threads or os.cpu_count() or 1)
    out_dir.mkdir(parents=True, exist_ok=True)

    parts = []
    with progress(transient=True) as bar:
        task = bar.add_task("decoding demonstration videos", total=3 * len(roots))
        for r in roots:
            parts.append(demo_samples(r, stride=stride, on_camera=lambda _k: bar.advance(task)))
    demos = Samples.concat(parts)
    err.print(f"demonstrations: {len(roots)} datasets, {len(demos)} samples (every {stride}. frame)")

    record = {"demonstrations": [str(r) for r in roots], "stride": stride}
    bc_opts = TrainOptions(epochs=epochs, lr=lr, batch=batch, seed=seed)
    if init is not None:
        net, _ = load_policy_net(init)
        record["init"] = str(init)
    else:
        net = new_net(demos)
    _train_stage(net, demos, out_dir / "bc", bc_opts, record, "cloning")
    summary: dict = {"bc": json.loads((out_dir / "bc/config.json").read_text())["history"][-1]}
    prev = out_dir / "bc"
    collected: list[Samples] = []
    for r in range(1, dagger_rounds + 1):
        stage = out_dir / f"dagger-{r}"
        stage.mkdir(exist_ok=True)
        cache = stage / "samples.npz"
        if cache.exists():
            new = Samples.load(cache)
            scores = json.loads((stage / "trials.json").read_text())
        else:
            from mmhri.robot.dagger import collect

            specs = [sp for sc in scenes for sp in trial_specs(sc, dagger_episodes, 200 + 10 * seed + r)]
            with progress() as bar:
                trials = bar.add_task(f"DAgger round {r}: trials driven by the policy", total=len(specs))
                n_workers = workers or os.cpu_count() or 1
                mode = "radar" if dagger_human == "radar" else "gt"
                new, scores = collect(specs, prev, n_workers, lambda _s, t=trials: bar.advance(t), mode)
            plain = [{k: [None if x is None else bool(x) for x in v] for k, v in sc.items()} for sc in scores]
            (stage / "human.txt").write_text(dagger_human + "\n")
            (stage / "trials.json").write_text(json.dumps(plain))
            new.save(cache.with_suffix(".tmp.npz"))
            os.replace(cache.with_suffix(".tmp.npz"), cache)  # last: its presence means the round was collected
        success = _success(scores)
        err.print(f"round {r}: the policy of the previous stage succeeded in {success} (% of {len(scores)} trials)")
        summary[f"dagger-{r}"] = {"trials_before": success}
        collected.append(new)
        agg = Samples.concat([demos, *collected])
        net, _ = load_policy_net(prev)
        opts = TrainOptions(epochs=dagger_epochs, lr=lr / 2, batch=batch, seed=seed + r)
        rounds_human = [_round_human(out_dir / f"dagger-{i}") for i in range(1, r + 1)]
        rec = {**record, "dagger_round": r, "dagger_samples": len(agg) - len(demos), "dagger_human": rounds_human}
        _train_stage(net, agg, stage, opts, rec, f"round {r}")
        prev = stage
    shutil.copyfile(prev / "model.safetensors", out_dir / "model.safetensors")
    final = json.loads((prev / "config.json").read_text())
    final["stage"] = prev.name
    # the datasets and the initial checkpoint by name: no path of the training machine in a checkpoint
    final["demonstrations"] = [Path(r).name for r in final.get("demonstrations", [])]
    if "init" in final:
        final["init"] = Path(final["init"]).name
    (out_dir / "config.json").write_text(json.dumps(final, indent=1))
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1))
    err.print(f"wrote {out_dir} (from {prev.name})")


def _round_human(stage: Path) -> str:
    """What made a collected DAgger round's instructions (rounds from before the option: truth)."""
    f = stage / "human.txt"
    return f.read_text().strip() if f.exists() else "truth"


def _train_stage(net, samples, stage_dir: Path, opts, record: dict, label: str) -> None:
    from mmhri.policy.learned_train import train

    done = 0
    cfg = stage_dir / "config.json"
    if cfg.exists():
        done = len(json.loads(cfg.read_text()).get("history", []))
    if done >= opts.epochs:
        err.print(f"{label}: done earlier ({stage_dir})")
        return
    steps = (len(samples) * (1 - opts.val_share)) // opts.batch
    with progress() as bar:
        task = bar.add_task(f"{label}: epoch {done + 1}/{opts.epochs}", total=int(steps) * (opts.epochs - done))

        def on_epoch(epoch: int, entry: dict) -> None:
            bar.update(task, description=f"{label}: epoch {min(epoch + 1, opts.epochs)}/{opts.epochs}")
            err.print(f"{label} epoch {epoch}: train loss {entry['train_loss']:.4f}, held-out {entry['val_loss']:.4f}")

        train(net, samples, stage_dir, opts, record, True, lambda e, k, loss: bar.advance(task), on_epoch)
