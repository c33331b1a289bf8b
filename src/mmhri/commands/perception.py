"""`mmhri train` and `mmhri evaluate`: the perception models."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from mmhri.commands._common import err, one_of, out, progress
from mmhri.errors import MmhriError
from mmhri.labels import static_class


def checkpoint_or_shipped(path: Path | str) -> Path:
    """A checkpoint option's directory: "shipped" names the model the package ships."""
    from mmhri.perception.checkpoint import shipped_checkpoint

    return Path(shipped_checkpoint()) if str(path) == "shipped" else Path(path)


def check_keep_best(ds, metric: str, val_split: str | None, method: str) -> None:
    """`--keep-best METRIC`: one clear line, before any training, where it cannot choose."""
    from mmhri.perception.metrics import POSE_METRICS, metric_direction
    from mmhri.perception.train import METHODS as DRP_METHODS

    metric_direction(metric)
    if not val_split:
        raise MmhriError(f"--keep-best {metric} chooses on a validation split: give --val-split")
    if method not in DRP_METHODS:
        raise MmhriError(f"--keep-best chooses among a DRP model's epochs; --method {method} keeps its last")
    if metric.removesuffix("_collar") in POSE_METRICS:
        first = ds.episodes(val_split)[:1]
        if first and "joints_m" not in ds.load(first[0], ("joints_m", "root_m")):
            raise MmhriError(f"--keep-best {metric}: {ds.root} split {val_split} has no poses to score it on")


def train_cmd(
    data: Annotated[Path, typer.Option(help="dataset directory")],
    out_dir: Annotated[Path, typer.Option("-o", "--out-dir", help="checkpoint directory")],
    split: Annotated[str, typer.Option(help="training split")] = "clear_train",
    method: Annotated[
        str,
        typer.Option(
            help="drp-mssm | drp-fusion | rpc-mssm | rpc-pose | drp-rdt (DRP + MSSM without points) | radhar | "
            "waveman (Table I's window classifiers) | pt-agcn (Table I's two-stage PT + AGCN) | rgb-agcn (the camera "
            "reference of the trials)"
        ),
    ] = "drp-mssm",
    epochs: Annotated[int, typer.Option(help="epochs (the paper's recipe: 10)")] = 10,
    lr: Annotated[float, typer.Option(help="AdamW learning rate (the paper's recipe: 1e-4)")] = 1e-4,
    batch: Annotated[int, typer.Option(help="frames per batch")] = 64,
    clip: Annotated[
        int, typer.Option(help="consecutive frames per clip: the memory runs over them (truncated BPTT)")
    ] = 4,
    scored: Annotated[
        int,
        typer.Option(help="last frames of each clip that get losses and the U-Nets (--batch / --scored clips a batch)"),
    ] = 2,
    carry_state: Annotated[
        bool,
        typer.Option(
            help="stateful truncated BPTT: each clip continues its stream's previous clip in the same episode, the "
            "memory's state carried over, so it learns the states of whole episodes (needs --clip = --scored)"
        ),
    ] = False,
    seed: Annotated[int, typer.Option(help="seed")] = 0,
    position_weight: Annotated[
        float,
        typer.Option(
            help="weight of the root's and the pose's losses against the classification's (DRP models; 0: "
            "classification alone, the root and pose heads untrained)"
        ),
    ] = 1.0,
    onset_weight: Annotated[
        float,
        typer.Option(
            help="extra weight of the classification's losses on the frames within --onset-s of a label change "
            "(a wave's first second; DRP models; 0: every frame alike)"
        ),
    ] = 0.0,
    onset_s: Annotated[float, typer.Option(help="how long after a label change --onset-weight holds (s)")] = 1.0,
    place_balance: Annotated[
        float,
        typer.Option(
            help="the classification's losses weigh each frame by count ** -this of the split's frames whose person "
            "stands at its place (0.5 m of ground range by 10 deg of azimuth): the rare near, far and wide waves "
            "weigh more (DRP models with poses; 0: every place alike, 1: every place the same total)"
        ),
    ] = 0.0,
    max_steps: Annotated[int | None, typer.Option(help="cap on steps per epoch (quick runs)")] = None,
    val_split: Annotated[str | None, typer.Option(help="split evaluated after each epoch")] = None,
    keep_best: Annotated[
        str | None,
        typer.Option(
            help="with --val-split: also keep the epoch best by this metric of its evaluation (ACC, FPR, "
            "recall_<class>, Static-F1, TE_cm, MPJPE_cm, ...; each its own direction) in OUT/best; DRP models"
        ),
    ] = None,
    resume: Annotated[bool, typer.Option(help="continue the checkpoint in --out-dir")] = False,
    init: Annotated[
        Path | None, typer.Option(help="start from this checkpoint's weights (fine-tune; 'shipped': the shipped model)")
    ] = None,
    threads: Annotated[
        int, typer.Option(help="torch threads per process (0: the cores shared among torchrun's local processes)")
    ] = 0,
    device: Annotated[str, typer.Option(help="auto (CUDA when present) | cpu | cuda")] = "auto",
    amp: Annotated[bool, typer.Option(help="bfloat16 mixed precision on CUDA")] = True,
    cpu_bf16: Annotated[
        bool,
        typer.Option(
            help="bfloat16 mixed precision on the CPU too: ~1.4x faster where it has AVX512-BF16 or AMX "
            "(benchmarks/train.py), several times slower where it has not (a warning says so); off: float32"
        ),
    ] = False,
    rdt_stream: Annotated[
        str | None,
        typer.Option(
            help="window (the paper's U-Nets over the whole 20-frame view, the default) | frames | profiles (each "
            "frame encoded once, to a vector or to feature profiles: a faster streaming step); with --init: changes "
            "the checkpoint's, its RDT networks start fresh"
        ),
    ] = None,
    memory: Annotated[
        str | None,
        typer.Option(
            help="the MSSM's state update: paper (h = a h + b x) | bounded (h = a h + (1 - a) b x, a running mean "
            "that cannot drift over a long stream; docs/perception.md); new models: paper"
        ),
    ] = None,
    pose_points: Annotated[
        bool | None,
        typer.Option(
            "--pose-points/--no-pose-points",
            help="the pose also from the points around the person (attention pooling of point features and positions "
            "relative to the located person); new models: on; with --init: adds or drops it (its layers start fresh)",
        ),
    ] = None,
    pose_frame: Annotated[
        str | None,
        typer.Option(
            help="the pose head's frame: radial (the person's, turned into the radar frame by the estimated root's "
            "azimuth; new models) | radar; with --init: changes the checkpoint's (its pose head fine-tunes)",
        ),
    ] = None,
    root_points: Annotated[
        bool | None,
        typer.Option(
            "--root-points/--no-root-points",
            help="the root's offset also from the points around the attention's position (their offsets from it, "
            "in its radial frame); new models: off; with --init: adds or drops it (the root's heads start fresh)",
        ),
    ] = None,
    root_attention: Annotated[
        bool | None,
        typer.Option(
            "--root-attention/--no-root-attention",
            help="the root anchored on its own point attention (learned on the root loss alone; needs --root-points) "
            "instead of the memory's; new models: off; with --init: adds it as a copy of the point attention",
        ),
    ] = None,
    root_features: Annotated[
        bool | None,
        typer.Option(
            "--root-features/--no-root-features",
            help="the root's attention and pooling read per-point features of their own (a copy of the Point "
            "Transformer's first stage, trained on the root alone; needs --root-attention); new models: off",
        ),
    ] = None,
    root_range: Annotated[
        bool | None,
        typer.Option(
            "--root-range/--no-root-range",
            help="the root's heads also read the person's range off the RT U-Net's map (a readout learned on the "
            "root's range; needs the window RDT stream); new models: off; with --init: the model starts as it was",
        ),
    ] = None,
    point_rank_db_per_decade: Annotated[
        float | None,
        typer.Option(
            help="the model's input cap keeps the strongest points of the 4-frame stack by energy + this x "
            "log10(range / 1 m): 0 the energy alone (new models), 40 the radar equation's R^4 undone (a far "
            "person's weaker returns kept); no weights change, so --init takes it",
        ),
    ] = None,
    knn: Annotated[
        int | None,
        typer.Option(
            help="neighbours each point attends to in the Point Transformer (new models: 16; fewer: a faster "
            "streaming step); no weights change, so --init takes it",
        ),
    ] = None,
    pose_prior: Annotated[
        bool | None,
        typer.Option(
            "--pose-prior/--no-pose-prior",
            help="the pose as a residual on the training poses' per-class median (weighted by the class "
            "probabilities); --init with it: the prior from this data, the pose head's last layer starts at zero",
        ),
    ] = None,
    pose_prototypes: Annotated[
        int | None,
        typer.Option(
            help="K: the pose as a residual on a mixture of K prototype poses (k-means of the training poses), "
            "weighted by a learned choice (0: none); --init with it: the prototypes from this data, the pose "
            "head's last layer and the choice start at zero; replaces --pose-prior",
        ),
    ] = None,
    train_only: Annotated[
        str | None,
        typer.Option(
            help="fine-tune one part alone, the rest frozen as served: pose (the pose head and the person pooling) | "
            "root (the root's offset and σ heads, their point pooling, own attention and RT range) | pose+root; the "
            "classification stays the checkpoint's; needs --init or --resume",
        ),
    ] = None,
) -> None:
    """Train a perception model; checkpoints (safetensors + config.json) after every epoch.

    On several processes (DDP): torchrun --nproc-per-node N -m mmhri.cli train ... (docs/scale.md)."""
    import functools
    import os

    import torch

    from mmhri.cluster import cpu_count
    from mmhri.data.format import Dataset
    from mmhri.perception.distributed import DEVICES, wants_cuda
    from mmhri.perception.train import TrainConfig, cpu_runs_bf16_natively, train

    one_of("--device", device, DEVICES)
    if threads < 0:
        raise MmhriError(f"--threads must be >= 0, got {threads}")
    local_procs = int(os.environ.get("LOCAL_WORLD_SIZE", "1"))
    torch.set_num_threads(threads or max(1, cpu_count() // local_procs))
    is_main = os.environ.get("RANK", "0") == "0"
    if train_only is not None:
        from mmhri.perception.train import PARTS

        one_of("--train-only", train_only, PARTS)
        if init is None and not resume:
            raise MmhriError("--train-only fine-tunes a trained model: give --init CK (or --resume)")
    if carry_state and scored != clip:
        raise MmhriError(f"--carry-state: a clip is its scored frames (--clip {clip} must equal --scored {scored})")
    if epochs < 1 or clip < 1 or not 1 <= scored <= clip or batch < scored or lr <= 0:
        raise MmhriError(
            "--epochs >= 1, --clip >= 1, 1 <= --scored <= --clip, --batch >= --scored and --lr > 0 are required"
        )
    ds = Dataset(data)
    ds.episodes(split)  # a missing split is one clear error
    if val_split:
        ds.episodes(val_split)
    if keep_best is not None:
        check_keep_best(ds, keep_best, val_split, method)
    init_path = None
    if init is not None:
        init_path = checkpoint_or_shipped(init)
        if resume:
            raise MmhriError("--init and --resume exclude each other")
        if not (Path(init_path) / "config.json").exists():
            raise MmhriError(f"--init {init}: not a checkpoint directory (no config.json)")
    if out_dir.exists() and not out_dir.is_dir():
        raise MmhriError(f"-o {out_dir}: exists and is not a directory")
    started = (out_dir / "config.json").exists() or (method == "pt-agcn" and (out_dir / "pose/config.json").exists())
    if resume and not started:
        raise MmhriError(f"{out_dir}: nothing to resume (no config.json)")
    if method == "pt-agcn" and not resume and started:
        raise MmhriError(f"{out_dir}: already holds a PT + AGCN checkpoint or its pose stage; use --resume")
    if not resume and (out_dir / "config.json").exists():
        raise MmhriError(f"{out_dir}: already holds a checkpoint; use --resume or another --out-dir")
    tc = TrainConfig(
        epochs=epochs,
        batch_frames=batch,
        clip_len=clip,
        scored_frames=scored,
        lr=lr,
        seed=seed,
        position_weight=position_weight,
        onset_weight=onset_weight,
        onset_s=onset_s,
        place_balance=place_balance,
        max_steps_per_epoch=max_steps,
        amp=amp,
        cpu_bf16=cpu_bf16,
        carry_state=carry_state,
        train_only=train_only,
        keep_best=keep_best,
    )
    if cpu_bf16 and not wants_cuda(device) and is_main and not cpu_runs_bf16_natively():
        err.print(
            "warning: --cpu-bf16 on a CPU without AVX512-BF16 or AMX: bfloat16 is emulated here, several times "
            "slower than float32 (8x measured); leave it off on this machine"
        )
    from mmhri.perception.drp import POSE_FRAMES, RDT_STREAMS
    from mmhri.perception.nets.mssm import MEMORY_FORMS
    from mmhri.perception.train import METHODS as DRP_METHODS

    if rdt_stream is not None:
        one_of("--rdt-stream", rdt_stream, RDT_STREAMS)
    if memory is not None:
        one_of("--memory", memory, MEMORY_FORMS)
    if pose_frame is not None:
        one_of("--pose-frame", pose_frame, POSE_FRAMES)
    model_options = {
        "rdt_stream": rdt_stream,
        "memory": memory,
        "pose_points": pose_points,
        "pose_frame": pose_frame,
        "root_points": root_points,
        "root_attention": root_attention,
        "root_features": root_features,
        "root_range": root_range,
        "point_rank_db_per_decade": point_rank_db_per_decade,
        "knn": knn,
        "pose_prior": pose_prior,
        "pose_prototypes": pose_prototypes,
    }
    overrides = {k: v for k, v in model_options.items() if v is not None} or None
    named = ", ".join("--" + k.replace("_", "-") for k in model_options)
    if overrides and resume:
        raise MmhriError(f"{named} cannot change a checkpoint being resumed")
    if overrides and method not in DRP_METHODS:
        raise MmhriError(f"{named} configure DRP models; --method {method} has none")
    if method in ("radhar", "waveman"):  # Table I's window classifiers, as checkpoints
        from mmhri.perception.window_methods import train_window_method

        if resume or init_path is not None:
            raise MmhriError(f"--method {method} trains from scratch (no --resume or --init)")
        train_window_method(data, split, out_dir, method, tc)
        err.print(f"wrote {method} checkpoint {out_dir} (evaluate it with mmhri evaluate)")
        return
    if method == "pt-agcn":  # the pose stage (resumable per epoch), then the AGCN on its skeletons
        from mmhri.perception.pt_agcn import require_pose, train_pt_agcn

        if init_path is not None:
            raise MmhriError("--method pt-agcn trains from scratch (no --init)")
        require_pose(ds, split)
        with progress() as bar:
            bar.add_task("PT + AGCN: the pose stage, then the AGCN", total=None)
            train_pt_agcn(data, split, out_dir, tc)
        err.print(f"wrote PT + AGCN checkpoint {out_dir} (evaluate it with mmhri evaluate)")
        return
    if method == "rgb-agcn":  # the AGCN on camera skeletons of the frames a camera sees
        from mmhri.perception.rgb_reference import train_rgb_reference

        if resume or init_path is not None:
            raise MmhriError("--method rgb-agcn trains from scratch (no --resume or --init)")
        train_rgb_reference(data, split, out_dir, tc)
        err.print(
            f"wrote RGB reference {out_dir} (use it in trials: the shipped one is perception/checkpoints/rgb_agcn)"
        )
        return
    fit = functools.partial(
        train, data, split, out_dir, method, tc, resume=resume, val_split=val_split, init=init_path, device=device,
        model_overrides=overrides,
    )  # fmt: skip
    if not is_main:  # another process of a torchrun: the first shows progress and writes the checkpoint
        fit()
        return
    from mmhri.perception.train import check_weights_fit

    check_weights_fit(ds, split, tc)  # loss weights the data cannot give: one line, before any progress bar
    if init_path is not None and not resume:  # a checkpoint its options do not fit: one line, before any progress bar
        from mmhri.perception.checkpoint import load_checkpoint
        from mmhri.perception.train import init_overrides

        load_checkpoint(init_path, warm_start=True, overrides=init_overrides(ds, overrides, train_only))
    with progress() as bar:
        task = bar.add_task("training", total=None)

        def on_step(epoch: int, step: int, stats: dict) -> None:
            bar.update(
                task,
                total=stats["n_steps"],
                completed=step + 1,
                description=f"epoch {epoch + 1}/{epochs} "
                + " ".join(f"{k} {v:.3f}" for k, v in stats.items() if k != "n_steps"),
            )

        def on_load(done: int, total: int) -> None:
            bar.update(task, total=total, completed=done, description=f"loading {split}")

        fit(on_step=on_step, on_load=on_load)
    err.print(f"wrote checkpoint {out_dir}")
    if keep_best is not None:
        from mmhri.perception.train import BEST_DIR

        best = json.loads((out_dir / "config.json").read_text())["train"]["best"]
        said = f"{keep_best} {best['value']:.4g}"
        err.print(f"best epoch on {val_split}: {best['epoch']} ({said}), kept in {out_dir / BEST_DIR}")


def train_track_cmd(
    init: Annotated[Path, typer.Option(help="the trained checkpoint to track the root of ('shipped': the shipped)")],
    data: Annotated[Path, typer.Option(help="dataset directory")],
    out_dir: Annotated[Path, typer.Option("-o", "--out-dir", help="checkpoint to write: init's, the track added")],
    split: Annotated[str, typer.Option(help="training split (whole episodes)")] = "clear_train",
    val_split: Annotated[str, typer.Option(help="split that chooses the epoch (smallest root error)")] = "clear_test",
    epochs: Annotated[int, typer.Option(help="epochs over the training episodes")] = 60,
    batch: Annotated[int, typer.Option(help="episodes per batch")] = 16,
    lr: Annotated[float, typer.Option(help="Adam learning rate")] = 3e-3,
    hidden: Annotated[int, typer.Option(help="the track's GRU state size (0: 16 for the root, 32 for the pose)")] = 0,
    seed: Annotated[int, typer.Option(help="seed")] = 0,
    threads: Annotated[int, typer.Option(help="torch threads (0: torch's default)")] = 0,
    pose: Annotated[
        bool, typer.Option("--pose", help="train a pose track instead (init needs a root track); val: smallest MPJPE")
    ] = False,
    points: Annotated[
        int, typer.Option(help="a pose track's learned embedding of the points near the root: its size (0: cues only)")
    ] = 0,
) -> None:
    """A learned root track for a trained checkpoint: how much of each frame's root to take, trained on
    the network's frozen outputs over whole episodes (docs/perception.md, "The served root"). With
    --pose, a pose track on a checkpoint that has its root track: the habits (the waving hand,
    sitting) carried through an episode (docs/perception.md, "The served pose")."""
    import torch

    from mmhri.data.format import Dataset
    from mmhri.perception.checkpoint import load_checkpoint
    from mmhri.perception.train_track import TrackTrainConfig, check_pose_track_init, train_track

    if threads < 0 or hidden < 0 or points < 0:
        raise MmhriError("--threads, --hidden and --points must be >= 0")
    if points and not pose:
        raise MmhriError("--points is a pose track's (--pose); a root track reads no points")
    if threads:
        torch.set_num_threads(threads)
    hidden = hidden or (32 if pose else 16)
    tc = TrackTrainConfig(epochs=epochs, batch_episodes=batch, lr=lr, hidden=hidden, points=points, seed=seed)
    init_path = checkpoint_or_shipped(init)
    ds = Dataset(data)
    n = {s: len(ds.episodes(s)) for s in (split, val_split)}
    if pose:  # before any progress is drawn: one line
        check_pose_track_init(load_checkpoint(init_path)[0], Path(init_path))
    with progress() as bar:
        task = bar.add_task("network outputs", total=sum(n.values()))

        def on_episode(s: str) -> None:
            bar.update(task, advance=1, description=f"network outputs: {s}")

        def on_epoch(row: dict) -> None:
            if bar.tasks[task].total != epochs:
                bar.update(task, total=epochs, completed=0)
            error = f"MPJPE {row['val_MPJPE_cm']:.2f}" if pose else f"TE {row['val_TE_cm']:.1f}"
            bar.update(
                task,
                advance=1,
                description=f"track epoch {row['epoch']}/{epochs} loss {row['loss']:.3f} {val_split} {error} cm",
            )

        train_track(init_path, data, split, val_split, out_dir, tc, on_episode=on_episode, on_epoch=on_epoch, pose=pose)
    what = "pose track" if pose else "root track"
    err.print(f"wrote checkpoint {out_dir} (with the {what}; evaluate it with mmhri evaluate)")


def average_cmd(
    checkpoints: Annotated[
        list[Path], typer.Argument(help="networks fine-tuned from one checkpoint (before mmhri train-track)")
    ],
    out_dir: Annotated[Path, typer.Option("-o", "--out-dir", help="checkpoint to write: the mean of their weights")],
) -> None:
    """Average the weights of fine-tunes of one checkpoint (a model soup): one network of the same size
    and step time as each (docs/perception.md, "Averaging fine-tunes"). Train
    the tracks on the average afterwards (mmhri train-track --init OUT)."""
    from mmhri.perception.weight_average import average_checkpoints

    average_checkpoints(checkpoints, out_dir)
    err.print(f"wrote checkpoint {out_dir} (the mean of {len(checkpoints)} networks; evaluate it with mmhri evaluate)")


def calibrate_cmd(
    checkpoint: Annotated[Path, typer.Option(help="checkpoint directory ('shipped': the shipped model)")],
    data: Annotated[Path, typer.Option(help="dataset directory")],
    split: Annotated[str, typer.Option(help="validation split of worlds the checkpoint never trained on")],
    out_dir: Annotated[Path, typer.Option("-o", "--out-dir", help="checkpoint to write: the same, calibrated")],
    max_fpr: Annotated[
        float | None,
        typer.Option(help="the highest FPR (0-1) the offsets may reach on the split (default: the network's own)"),
    ] = None,
    threads: Annotated[int, typer.Option(help="torch threads (0: torch's default)")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="print the calibration record as one JSON object")] = False,
) -> None:
    """Fit the served decision's logit offsets on a validation split: the mean of the classes' recalls
    at its highest, the FPR no higher than --max-fpr (docs/perception.md, "The decision's operating
    point"). Writes a copy of the checkpoint that serves them; the weights and tracks are unchanged."""
    import torch

    from mmhri.perception.calibrate import calibrate_checkpoint, check_calibration

    if threads < 0 or (max_fpr is not None and not 0 <= max_fpr <= 1):
        raise MmhriError("--threads must be >= 0 and --max-fpr within 0-1")
    if threads:
        torch.set_num_threads(threads)
    path = checkpoint_or_shipped(checkpoint)
    _, _, ds = check_calibration(path, data, split, out_dir)  # one line, before any progress is drawn
    with progress(transient=True) as bar:
        task = bar.add_task(f"network logits: {split}", total=len(ds.episodes(split)))
        record = calibrate_checkpoint(path, data, split, out_dir, max_fpr, on_episode=lambda: bar.advance(task))
    if as_json:
        out.print_json(json.dumps(record))
    else:
        table = Table(title=f"{split}: network -> calibrated")
        for col in ("", "network", "calibrated"):
            table.add_column(col, justify="right")
        for key in record["calibrated"]:
            name = ds.classes[int(key.split("_")[1])] if key.startswith("recall_") else key
            table.add_row(name, *(f"{100 * record[r][key]:.1f}" for r in ("network", "calibrated")))
        out.print(table)
        actions = [c for i, c in enumerate(ds.classes) if i != static_class(ds.classes)]
        offsets = ", ".join(f"{c} {o:+.2f}" for c, o in zip(actions, record["action_offsets"], strict=True))
        out.print(f"offsets: active {record['active_offset']:+.2f}; actions {offsets}")
    err.print(f"wrote checkpoint {out_dir} (calibrated on {split}; evaluate it with mmhri evaluate)")


def evaluate_cmd(
    checkpoint: Annotated[Path, typer.Option(help="checkpoint directory ('shipped': the shipped model)")],
    data: Annotated[Path, typer.Option(help="dataset directory")],
    split: Annotated[
        str,
        typer.Option(
            help="split to evaluate; a comma list evaluates each (one table row each; with --json one object "
            "keyed by split)"
        ),
    ],
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
    every: Annotated[int, typer.Option(help="evaluate every n-th episode of the split (a quick look)")] = 1,
    max_frames: Annotated[int, typer.Option(help="stop adding episodes once this many frames are in (0: all)")] = 0,
    resamples: Annotated[
        int, typer.Option(help="bootstrap draws of the episodes for each metric's 95 % interval (0: none)")
    ] = 1000,
    config: Annotated[
        Path | None,
        typer.Option(help="runtime TOML whose [tracker] confirms the gestures (default: the served defaults)"),
    ] = None,
    by_range: Annotated[
        bool, typer.Option("--by-range", help="the classification by the person's true ground range, too")
    ] = False,
    by_subject: Annotated[
        bool, typer.Option("--by-subject", help="the classification of each person of the split, too")
    ] = False,
    threads: Annotated[int, typer.Option(help="torch threads (0: torch's default)")] = 0,
) -> None:
    """Metrics of a checkpoint on a split (docs/metrics.md); whole episodes, so the memory runs as on a robot.
    Each metric with its 95 % interval over the split's episodes (bootstrap, seed 0), and what the
    stage tracker makes of the gestures (confirmed waves, their delay, false confirmations)."""
    from mmhri.data.format import Dataset
    from mmhri.perception.evaluate import check_by_range, check_by_subject, evaluate_checkpoint
    from mmhri.perception.metrics import ConfirmRule
    from mmhri.runtime.config import runtime_config

    checkpoint = checkpoint_or_shipped(checkpoint)
    tracker = runtime_config(config).tracker
    rule = ConfirmRule(tracker.confirm_k, tracker.confirm_n, tracker.min_p_active)

    if every < 1 or max_frames < 0 or resamples < 0 or threads < 0:
        raise MmhriError("--every must be >= 1, --max-frames, --resamples and --threads >= 0")
    if threads:
        import torch

        torch.set_num_threads(threads)
    ds = Dataset(data)
    splits = [s.strip() for s in split.split(",") if s.strip()]
    if not splits:
        raise MmhriError("--split: give a split name (or a comma list)")
    chosen: dict[str, list[str]] = {}
    for name in splits:  # every split checked before any is evaluated
        ids, n = [], 0
        for ep in ds.episodes(name)[::every]:
            if max_frames and n >= max_frames:
                break
            ids.append(ep)
            n += int(ds.meta(ep).get("n_frames", 0))
        if by_range:
            check_by_range(ds, name, ids)
        if by_subject:
            check_by_subject(ds, name, ids)
        chosen[name] = ids
    results, meta = {}, {}
    with progress(transient=True) as bar:  # on stderr: --json output stays one object
        for name, ids in chosen.items():
            task = bar.add_task(f"evaluating {len(ids)} episodes of {name}", total=len(ids))
            m, cm, meta = evaluate_checkpoint(
                checkpoint,
                ds,
                name,
                ids,
                on_episode=lambda task=task: bar.advance(task),
                resamples=resamples,
                confirm_rule=rule,
                by_range=by_range,
                by_subject=by_subject,
            )
            results[name] = _strict_json(m)  # a metric that is undefined on this split (NaN) is null
            results[name]["confusion"] = cm.tolist()
    if as_json:
        print(json.dumps(results[splits[0]] if len(splits) == 1 else results))
        return
    if len(splits) > 1:
        out.print(_splits_table(results, ds.classes, f"{meta.get('method', '?')} on {data}"))
    else:
        _print_split(results[splits[0]], ds.classes, f"{meta.get('method', '?')} on {data}:{splits[0]}", resamples)
    for name in splits if by_range else []:
        rows = results[name].get("by_ground_range", [])  # (none where the predictions carry no true root)
        out.print(_range_table(rows, ds.classes, f"{name}: by the person's ground range"))
    for name in splits if by_subject else []:
        out.print(_subject_table(results[name].get("by_subject", []), ds.classes, f"{name}: by person"))


def _print_split(m: dict, classes: list[str], title: str, resamples: int) -> None:
    """One split's metrics (each over its interval, if any) and its confusion matrix."""
    t = Table(title=title)
    t.add_column("metric")
    t.add_column("value")
    t.add_column(f"95 % interval ({m.get('episodes', '?')} episodes resampled)" if resamples else "")
    for k, v in m.items():
        if not k.endswith("_ci95") and k not in ("confusion", "by_ground_range", "by_subject"):
            ci = m.get(f"{k}_ci95")
            t.add_row(k, f"{v:.4f}" if isinstance(v, float) else str(v), f"{ci[0]:.4f} – {ci[1]:.4f}" if ci else "")
    out.print(t)
    c = Table(title="confusion (frames; rows: true class, columns: predicted)")
    c.add_column("true \\ predicted")
    for name in classes:
        c.add_column(name, justify="right")
    for name, row in zip(classes, m["confusion"], strict=False):
        c.add_row(name, *map(str, row))
    out.print(c)


def _strict_json(v):
    """NaN (a metric undefined on a split) and inf (the last range bin's open end) as None, in
    nested rows too: strict JSON."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _strict_json(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_strict_json(x) for x in v]
    return v


def _subject_table(rows: list[dict], classes: list[str], title: str) -> Table:
    """A row per person (`metrics.per_subject`): episodes, frames, ACC, FPR, each action's recall."""
    static = static_class(classes)
    actions = [i for i in range(len(classes)) if i != static]
    t = Table(title=title)
    for col in ("person", "episodes", "frames", "ACC %", "FPR %", *(f"{classes[i]} %" for i in actions)):
        t.add_column(col, justify="right")
    for r in rows:
        t.add_row(
            r["subject"],
            str(r["episodes"]),
            f"{r['frames']} ({100 * r['share']:.0f} %)",
            *(_pct(r.get(k)) for k in ("ACC", "FPR", *(f"recall_{i}" for i in actions))),
        )
    return t


def _pct(v) -> str:
    """A fraction as a percentage cell; '–' where it is undefined (a class the rows' frames lack)."""
    return "–" if v is None else f"{100 * v:.1f}"


def _range_table(rows: list[dict], classes: list[str], title: str) -> Table:
    """A row per ground-range bin (`metrics.by_ground_range`): frames, ACC, FPR, each action's recall."""
    static = static_class(classes)
    actions = [i for i in range(len(classes)) if i != static]
    t = Table(title=title)
    for col in ("ground range (m)", "frames", "ACC %", "FPR %", *(f"{classes[i]} %" for i in actions)):
        t.add_column(col, justify="right")

    for r in rows:
        hi = "" if r["hi_m"] is None else f"{r['hi_m']:g}"
        t.add_row(
            f"{r['lo_m']:g}–{hi}",
            f"{r['frames']} ({100 * r['share']:.0f} %)",
            _pct(r.get("ACC")),
            _pct(r.get("FPR")),
            *(_pct(r.get(f"recall_{i}")) for i in actions),
        )
    return t


def _splits_table(results: dict[str, dict], classes: list[str], title: str) -> Table:
    """A column per split, a row per headline metric: its value over its 95 % interval, if any."""
    static = static_class(classes)
    recalls = [f"recall_{i}" for i in range(len(classes)) if i != static]
    keys = [
        k for k in ["ACC", "FPR", *recalls, "TE_cm", "MPJPE_cm"] if any(r.get(k) is not None for r in results.values())
    ]
    t = Table(title=title, caption="each value over its 95 % interval (episodes resampled)")
    t.add_column("metric")
    for name, m in results.items():
        t.add_column(f"{name} ({m.get('episodes', '?')} ep.)", justify="right")
    for k in keys:
        scale, unit = (1.0, "cm") if k.endswith("_cm") else (100.0, "%")
        label = f"recall {classes[int(k.split('_')[1])]}" if k.startswith("recall_") else k.removesuffix("_cm")
        cells = []
        for m in results.values():
            v, ci = m.get(k), m.get(f"{k}_ci95")
            cell = "–" if v is None else f"{v * scale:.1f}"
            cells.append(cell + (f"\n[{ci[0] * scale:.1f}, {ci[1] * scale:.1f}]" if v is not None and ci else ""))
        t.add_row(f"{label} ({unit})", *cells)
    return t
