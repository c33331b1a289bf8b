"""`mmhri bench`: the paper's benchmark tables."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from mmhri.commands._common import err
from mmhri.errors import MmhriError

app = typer.Typer(help="Benchmarks: Table I.", no_args_is_help=True, rich_markup_mode=None)


@app.command("table1")
def table1(
    data: Annotated[Path, typer.Option(help="a dataset made by `mmhri data generate --preset mmhri-paper`")],
    out_dir: Annotated[
        Path, typer.Option("-o", "--out-dir", help="where table1.md, table1.json and the checkpoints go")
    ] = Path("table1"),
    epochs: Annotated[int, typer.Option(help="epochs per method (the paper's recipe: 10)")] = 10,
    lr: Annotated[float, typer.Option(help="AdamW learning rate (the paper's recipe: 1e-4)")] = 1e-4,
    seed: Annotated[int, typer.Option(help="seed")] = 0,
    max_steps: Annotated[int | None, typer.Option(help="cap on steps per epoch (quick runs)")] = None,
    methods: Annotated[
        str, typer.Option(help="comma-separated subset of: radhar,waveman,pt-agcn,drp-fusion,drp-mssm,rgb-agcn")
    ] = "radhar,waveman,pt-agcn,drp-fusion,drp-mssm,rgb-agcn",
    protocol: Annotated[
        str,
        typer.Option(
            help="'paper': train on the clear office only; 'randomised': clear office + randomised training worlds"
        ),
    ] = "paper",
    parallel: Annotated[
        int, typer.Option(help="methods trained at once as Ray tasks on this machine (1: one after another)")
    ] = 1,
    address: Annotated[
        str | None, typer.Option(help="a Ray cluster to run the methods on ('auto': the one `ray start` made here)")
    ] = None,
) -> None:
    """Train and evaluate every method; write Table I and the generalisation tables (Markdown + JSON).

    Resumable: a rerun with the same options keeps the finished methods and continues the DRP models."""
    from mmhri.data.format import Dataset
    from mmhri.perception.bench import METHODS, PROTOCOLS, run_table1
    from mmhri.perception.train import TrainConfig

    chosen = [m.strip() for m in methods.split(",") if m.strip()]
    unknown = [m for m in chosen if m not in METHODS]
    if unknown:
        raise MmhriError(f"--methods: unknown {unknown} (known: {', '.join(METHODS)})")
    if parallel < 1:
        raise MmhriError(f"--parallel must be >= 1, got {parallel}")
    if protocol not in PROTOCOLS:
        raise MmhriError(f"--protocol: unknown {protocol!r} (known: {', '.join(PROTOCOLS)})")
    ds = Dataset(data)
    missing = [s for s in PROTOCOLS[protocol].split("+") if s not in ds.splits]
    if missing:
        raise MmhriError(
            f"{data}: no {missing[0]} split; make the dataset with `mmhri data generate --preset mmhri-paper`"
            + (" and add worlds with `--preset randomised --extend`" if protocol == "randomised" else "")
        )
    run_table1(
        data,
        out_dir,
        TrainConfig(epochs=epochs, lr=lr, seed=seed, max_steps_per_epoch=max_steps),
        chosen,
        log=lambda s: err.print(s, highlight=False),
        protocol=protocol,
        parallel=parallel,
        ray_address=address,
    )
    err.print(f"wrote {out_dir / 'table1.md'} and {out_dir / 'table1.json'}")


@app.command("radhar")
def radhar(
    data: Annotated[Path, typer.Option(help="RadHAR converted by `mmhri data import-radhar`")],
    out_dir: Annotated[Path, typer.Option("-o", "--out-dir")] = Path("radhar-bench"),
    epochs: Annotated[int, typer.Option(help="epochs per method")] = 10,
    lr: Annotated[float, typer.Option(help="AdamW learning rate")] = 1e-4,
    seed: Annotated[int, typer.Option(help="seed")] = 0,
    max_steps: Annotated[int | None, typer.Option(help="cap on steps per epoch (quick runs)")] = None,
) -> None:
    """Real radar data: train RadHAR's network and the RPC stream + MSSM on RadHAR Train, report Test accuracy."""
    from mmhri.data.format import Dataset
    from mmhri.perception.bench import RADHAR_PUBLISHED_ACC, run_radhar
    from mmhri.perception.train import TrainConfig

    ds = Dataset(data)
    if set(ds.splits) != {"train", "test"}:
        raise MmhriError(f"{data}: expected splits train and test (make it with `mmhri data import-radhar`)")
    res = run_radhar(
        data,
        out_dir,
        TrainConfig(epochs=epochs, lr=lr, seed=seed, max_steps_per_epoch=max_steps),
        log=lambda s: err.print(s, highlight=False),
    )
    for name, r in res["methods"].items():
        err.print(f"{name}: test ACC {r['ACC']:.1%} (published RadHAR: {RADHAR_PUBLISHED_ACC:.2%})")
