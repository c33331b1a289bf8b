"""`mmhri data`: generate datasets from the simulator, report their realism."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer

from mmhri.commands._common import err, one_of, progress
from mmhri.dsp.pointcloud import DEFAULT_THRESHOLD_DB
from mmhri.errors import MmhriError

app = typer.Typer(help="Datasets: generate (simulator), report.", no_args_is_help=True, rich_markup_mode=None)


@app.command("generate")
def generate_cmd(
    out_dir: Annotated[Path, typer.Option("-o", "--out-dir", help="dataset directory (must be new or empty)")],
    preset: Annotated[
        str | None,
        typer.Option(
            help="'mmhri-paper': the paper-shaped dataset (clear office training, test worlds); 'randomised': --frames "
            "frames in randomised training worlds (alone, or added to a dataset with --extend: the worlds "
            "after the ones it has)"
        ),
    ] = None,
    scene: Annotated[str | None, typer.Option(help="a scene file or preset (instead of --preset)")] = None,
    frames: Annotated[
        int, typer.Option(help="frames to make with --scene or --preset randomised (default 2000 / 20000)")
    ] = 0,
    subjects: Annotated[int, typer.Option(help="random subjects with --scene")] = 4,
    mix: Annotated[
        str, typer.Option(help="time share of static,azimuth_wave,radial_wave,body_move")
    ] = "0.32,0.24,0.24,0.2",
    scale: Annotated[float, typer.Option(help="scale the preset's frame counts (e.g. 0.1 for a quick look)")] = 1.0,
    splits: Annotated[
        str | None,
        typer.Option(
            help="with --preset mmhri-paper: only these of its splits (comma list; each episode as the whole "
            "preset makes it), e.g. more test episodes: --scale 5 --splits occlusion_test,cross_env_test"
        ),
    ] = None,
    episode_seconds: Annotated[
        float, typer.Option(help="length of one episode (default 20 s; 10 s in randomised worlds)")
    ] = 0.0,
    seed: Annotated[int, typer.Option(help="dataset seed")] = 0,
    workers: Annotated[int, typer.Option(help="processes, or local Ray CPUs (default: all cores)")] = 0,
    backend: Annotated[
        str, typer.Option(help="process (a pool on this machine) | ray (Ray tasks: local, or a cluster with --address)")
    ] = "process",
    address: Annotated[
        str | None, typer.Option(help="Ray cluster to join with --backend ray ('auto': the one `ray start` made here)")
    ] = None,
    extend: Annotated[bool, typer.Option(help="add the episodes to the existing dataset in --out-dir")] = False,
    threshold_db: Annotated[
        float,
        typer.Option(
            help="the point cloud's energy threshold above the noise floor (dB; recorded in the manifest, and a "
            "model trained on the dataset is served with it)"
        ),
    ] = DEFAULT_THRESHOLD_DB,
) -> None:
    """Generate a dataset (simulate, run the DSP, write episodes + manifest)."""
    import os
    import shutil
    import time

    from mmhri.cluster import cpu_count
    from mmhri.data.generate import (
        BACKENDS,
        default_options,
        fingerprint,
        generate,
        next_random_world,
        paper_preset,
        randomised_specs,
        resumable,
        scene_specs,
    )
    from mmhri.io_utils import check_writable_dir
    from mmhri.sim.scene import load_scene

    if (preset is None) == (scene is None):
        raise MmhriError("give exactly one of --preset mmhri-paper or --scene FILE")
    if preset is not None and preset not in ("mmhri-paper", "randomised"):
        raise MmhriError(f"unknown preset {preset!r} (known: mmhri-paper, randomised)")
    if splits is not None and preset != "mmhri-paper":
        raise MmhriError("--splits goes with --preset mmhri-paper")
    if extend and preset != "randomised":
        raise MmhriError("--extend goes with --preset randomised (it adds randomised training worlds to a dataset)")
    one_of("--backend", backend, BACKENDS)
    if address is not None and backend != "ray":
        raise MmhriError("--address goes with --backend ray")
    if workers < 0:
        raise MmhriError(f"--workers must be >= 0 (0: all cores), got {workers}")
    frames = frames or (20_000 if preset == "randomised" else 2000)
    episode_seconds = episode_seconds or (10.0 if preset == "randomised" else 20.0)
    if scale <= 0 or episode_seconds < 2.0 or frames < 1 or subjects < 1:
        raise MmhriError("--scale must be > 0, --episode-seconds >= 2, --frames and --subjects >= 1")
    if not 0 <= threshold_db <= 60:
        raise MmhriError(f"--threshold-db must be within 0-60 dB, got {threshold_db:g}")
    try:
        mix_t = tuple(float(x) for x in mix.split(","))
        assert len(mix_t) == 4 and min(mix_t) >= 0 and sum(mix_t) > 0
    except (ValueError, AssertionError):
        raise MmhriError(f"--mix needs four non-negative numbers, got {mix!r}") from None
    first_world = 0  # with --extend: the worlds after the dataset's own (`next_random_world`)
    if extend:
        from mmhri.data.format import Dataset

        manifest = Dataset(out_dir).manifest
        base_seed = manifest.get("info", {}).get("seed", seed)
        if base_seed != seed:
            raise MmhriError(f"{out_dir} was made with --seed {base_seed}; extend it with the same seed (its people)")
        first_world = next_random_world([e["id"] for e in manifest["episodes"]])
    elif out_dir.exists() and any(out_dir.iterdir()):
        raise MmhriError(f"{out_dir}: exists and is not empty (nothing was overwritten)")
    # a new dataset is made in a hidden directory beside it and renamed when complete, so an
    # interrupted run leaves nothing that blocks the next one: the same command resumes it (its
    # finished episodes are reused), any other starts that directory afresh
    check_writable_dir(out_dir.parent if not extend else out_dir)
    work_dir = out_dir if extend else out_dir.parent / f".{out_dir.name}.partial"

    def make_specs():
        if scene is not None:
            load_scene(scene)  # validate before any work
            specs = scene_specs(scene, frames, subjects, seed, episode_seconds, mix_t)
            return specs, {"scene": scene, "frames": frames, "subjects": subjects, "seed": seed, "mix": mix_t}
        if preset == "randomised":
            specs = randomised_specs(
                work_dir / "worlds", seed, int(round(frames * scale)), episode_seconds, first_world=first_world
            )
            return specs, {
                "preset": preset,
                "frames": frames,
                "scale": scale,
                "seed": seed,
                "episode_s": episode_seconds,
            }
        specs = paper_preset(seed, scale, episode_seconds)
        info = {"preset": preset, "scale": scale, "seed": seed, "episode_s": episode_seconds}
        if splits is not None:
            known = list(dict.fromkeys(s.split for s in specs))
            wanted = [w.strip() for w in splits.split(",") if w.strip()]
            if not wanted or set(wanted) - set(known):
                raise MmhriError(f"--splits {splits!r}: the preset's splits are {', '.join(known)}")
            specs, info["splits"] = [s for s in specs if s.split in wanted], wanted
        return specs, info

    specs, info = make_specs()
    options = replace(default_options(), threshold_db=threshold_db)
    resume = resumable(work_dir, fingerprint(specs, options))
    if work_dir != out_dir and work_dir.exists() and not resume:
        shutil.rmtree(work_dir)
        specs, info = make_specs()  # its worlds, written afresh
    if resume:
        err.print(f"resuming the interrupted run in {work_dir} (its finished episodes are kept)")
    n_workers = workers or cpu_count()
    t0 = time.perf_counter()
    with progress() as bar:
        where = f"Ray at {address}" if address else f"{n_workers} {'Ray CPUs' if backend == 'ray' else 'workers'}"
        task = bar.add_task(f"episodes ({where})", total=len(specs))
        generate(
            specs,
            work_dir,
            options,
            workers=n_workers,
            on_episode=lambda s: bar.advance(task),
            info=info,
            extend=extend,
            backend=backend,
            ray_address=address,
        )
    if work_dir != out_dir:  # complete: the dataset appears under its name in one rename
        if out_dir.exists():
            out_dir.rmdir()
        os.replace(work_dir, out_dir)
    total = sum(round(s.duration_s * 10) for s in specs)
    err.print(f"wrote {out_dir}: {len(specs)} episodes, {total} frames in {time.perf_counter() - t0:.0f} s")


@app.command("report")
def report_cmd(
    dataset: Annotated[Path, typer.Argument(help="dataset directory")],
    out_dir: Annotated[
        Path | None,
        typer.Option("-o", "--out-dir", help="where report.md, report.json and figures go (default DIR/report)"),
    ] = None,
    radhar: Annotated[
        Path | None, typer.Option(help="RadHAR data directory, to compare with real point clouds")
    ] = None,
) -> None:
    """Realism statistics and figures of a dataset (points per frame, SNR, Doppler, curtain, ghosts)."""
    from mmhri.data.format import Dataset
    from mmhri.data.report import write_report
    from mmhri.io_utils import check_writable_dir

    ds = Dataset(dataset)
    target = check_writable_dir(out_dir or dataset / "report")
    path = write_report(ds, target, radhar)
    err.print(f"wrote {path}")


SHARD_EPISODES = 256
ShardEpisodes = Annotated[
    int,
    typer.Option(help="episodes per shard file (many short takes load in seconds); 0: one file per episode"),
]


@app.command("import")
def import_cmd(
    source: Annotated[Path, typer.Argument(help="a file or a directory of recordings (searched recursively)")],
    out_dir: Annotated[Path, typer.Option("-o", "--out-dir", help="new dataset directory")],
    layout: Annotated[
        str, typer.Option(help="ti-visualiser (TI mmWave demo visualiser CSV) | csv | npz (with --columns) | radhar")
    ] = "ti-visualiser",
    frame_rate: Annotated[
        float, typer.Option("--frame-rate", help="frames/s of the recordings (stored in the dataset)")
    ] = 0.0,
    columns: Annotated[
        str, typer.Option(help="column map for csv/npz, e.g. 'frame=Frame#,x=X,y=Y,z=Z,velocity=Doppler,energy=SNR'")
    ] = "",
    energy_unit: Annotated[
        str,
        typer.Option(help="unit of the energy column: db | linear (power) | amplitude | tenth-db (TI's snr side info)"),
    ] = "",
    label_from: Annotated[
        str, typer.Option(help="folder (the class folder) | 'name:REGEX' (first group) | file (--labels)")
    ] = "folder",
    labels: Annotated[
        Path | None, typer.Option(help="label file: CSV rows file,label[,split] (paths relative to SOURCE)")
    ] = None,
    split_from: Annotated[
        str, typer.Option(help="folder (SOURCE/SPLIT/CLASS/file) | file (--labels) | a split name for all")
    ] = "folder",
    classes: Annotated[
        str, typer.Option(help="comma-separated class names in index order (default: the labels found, sorted)")
    ] = "",
    stride: Annotated[int, typer.Option(help="keep every n-th frame (e.g. 3: 30 frames/s -> 10)")] = 1,
    max_points: Annotated[int, typer.Option(help="points kept per frame (strongest first); the rest are counted")] = 64,
    shard_episodes: ShardEpisodes = SHARD_EPISODES,
) -> None:
    """Import point-cloud recordings of any radar (TI visualiser CSV, other CSV/NPZ layouts, RadHAR) as a dataset."""
    from mmhri.data.pointcloud_import import (
        CSV_CHECK_BYTES,
        LAYOUTS,
        ColumnMap,
        LabelRule,
        find_files,
        import_point_clouds,
        read_frames,
    )
    from mmhri.data.radhar import RADHAR_FRAME_RATE_HZ

    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise MmhriError(f"-o {out_dir}: exists and is not an empty directory (nothing was overwritten)")
    if shard_episodes < 0:
        raise MmhriError(f"--shard-episodes must be >= 0 (0: a file per episode), got {shard_episodes}")
    if not source.exists():
        raise MmhriError(f"{source}: no such file or directory")
    one_of("--layout", layout, (*LAYOUTS, "csv", "npz", "radhar"))
    if layout in LAYOUTS:
        preset = LAYOUTS[layout]
        cmap = (
            ColumnMap.parse(columns, energy_unit or preset.energy_unit)
            if columns
            else ColumnMap(**{**preset.__dict__, **({"energy_unit": energy_unit} if energy_unit else {})})
        )
    elif layout in ("csv", "npz"):
        if not columns:
            raise MmhriError(f"--layout {layout} needs --columns (which column is frame, x, y, z, velocity, energy)")
        cmap = ColumnMap.parse(columns, energy_unit or "db")
    else:
        cmap = None
    rate = frame_rate or (RADHAR_FRAME_RATE_HZ if layout == "radhar" else 0.0)
    if not rate > 0:
        raise MmhriError("--frame-rate is required: the frames/s of the recordings (TI's demos often run at 10 or 30)")
    kind = "radhar" if layout == "radhar" else ("npz" if layout == "npz" else "csv")
    files = list(find_files(source, kind))
    if not files:
        raise MmhriError(f"{source}: no {kind} files found")
    root = source if source.is_dir() else source.parent
    rule = LabelRule(label_from, labels, split_from)
    names = [c.strip() for c in classes.split(",") if c.strip()] or None
    read_frames(
        files[0], kind, cmap, max_bytes=CSV_CHECK_BYTES
    )  # a wrong column map or unit: one line before anything starts
    rule.labels(files, root)
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        with progress() as bar:
            task = bar.add_task(f"importing {len(files)} files", total=len(files))
            summary = import_point_clouds(
                files,
                root,
                out_dir,
                kind,
                rule,
                rate,
                cmap,
                stride,
                max_points,
                names,
                on_file=lambda: bar.advance(task),
                shard_episodes=shard_episodes,
            )
    except BaseException:
        import shutil

        shutil.rmtree(out_dir, ignore_errors=True)  # nothing half-written is left behind
        raise
    err.print(
        f"wrote {out_dir}: {summary['episodes']} episodes, {summary['frames']} frames at {rate / stride:g} frames/s, "
        f"classes {', '.join(summary['classes'])}, splits "
        + ", ".join(f"{k} ({v})" for k, v in sorted(summary["splits"].items()))
        + (
            f"; {summary['points_dropped']} points over --max-points {max_points} dropped (the weakest)"
            if summary["points_dropped"]
            else ""
        )
        + (f"; {summary['empty_files']} files without points skipped" if summary["empty_files"] else "")
    )


@app.command("import-radhar")
def import_radhar_cmd(
    root: Annotated[Path, typer.Argument(help="RadHAR data directory (with Train/ and Test/)")],
    out_dir: Annotated[Path, typer.Option("-o", "--out-dir", help="new dataset directory")],
    stride: Annotated[int, typer.Option(help="keep every n-th frame (RadHAR records ~30 frames/s)")] = 3,
    max_points: Annotated[int, typer.Option(help="points kept per frame (strongest first)")] = 64,
    shard_episodes: ShardEpisodes = SHARD_EPISODES,
) -> None:
    """Convert the real RadHAR point clouds into the mmHRI dataset format."""
    from mmhri.data.radhar import import_radhar, list_files

    if out_dir.exists() and any(out_dir.iterdir()):
        raise MmhriError(f"{out_dir}: exists and is not empty (nothing was overwritten)")
    if stride < 1 or max_points < 1 or shard_episodes < 0:
        raise MmhriError("--stride and --max-points must be >= 1, --shard-episodes >= 0")
    n = len(list_files(root, "Train")) + len(list_files(root, "Test"))
    with progress() as bar:
        task = bar.add_task("RadHAR files", total=n)
        import_radhar(
            root, out_dir, max_points, stride, on_file=lambda: bar.advance(task), shard_episodes=shard_episodes
        )
    err.print(f"wrote {out_dir}")
