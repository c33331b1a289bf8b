"""`mmhri bench`: the paper's benchmark tables."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from mmhri.commands._common import err, one_of
from mmhri.errors import MmhriError

app = typer.Typer(
    help="Benchmarks: Table I, any dataset's splits (run), RadHAR.", no_args_is_help=True, rich_markup_mode=None
)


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
        str,
        typer.Option(
            help="comma-separated subset of: radhar,waveman,pt-agcn,drp-fusion,drp-mssm,rgb-agcn; "
            "and the ablations drp-rdt (DRP + MSSM without points), rpc-mssm (without the RDT stream)"
        ),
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

    Resumable: a rerun with the same options keeps the finished methods and continues any other after its
    last finished epoch."""
    from mmhri.data.format import Dataset
    from mmhri.perception.bench import ABLATIONS, METHODS, PROTOCOLS, run_table1
    from mmhri.perception.train import TrainConfig

    chosen = [m.strip() for m in methods.split(",") if m.strip()]
    unknown = [m for m in chosen if m not in METHODS + ABLATIONS]
    if unknown:
        raise MmhriError(f"--methods: unknown {unknown} (known: {', '.join(METHODS + ABLATIONS)})")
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


BenchEpochs = Annotated[int, typer.Option(help="epochs per method (the recipe: 10)")]
BenchLr = Annotated[float, typer.Option(help="AdamW learning rate (the recipe: 1e-4)")]
BenchMaxSteps = Annotated[int | None, typer.Option(help="cap on steps per epoch (quick runs)")]
BenchMemory = Annotated[
    str, typer.Option(help="the DRP methods' MSSM update: paper | bounded (a running mean; docs/perception.md)")
]


def _run_bench(
    data: Path,
    out_dir: Path,
    train: str,
    test: str,
    methods: str,
    tc_kw: dict,
    lr_by_method: dict | None = None,
    memory: str = "paper",
) -> dict:
    from mmhri.perception.nets.mssm import MEMORY_FORMS
    from mmhri.perception.split_bench import run_bench
    from mmhri.perception.train import TrainConfig

    one_of("--memory", memory, MEMORY_FORMS)
    tests = [s.strip() for s in test.split(",") if s.strip()]
    chosen = [m.strip() for m in methods.split(",") if m.strip()]
    if not tests or not chosen:
        raise MmhriError("--test and --methods need at least one name each")
    if tc_kw["epochs"] < 1 or tc_kw["lr"] <= 0 or tc_kw["batch_frames"] < 2:
        raise MmhriError("--epochs >= 1, --lr > 0 and --batch >= 2 are required")
    res = run_bench(
        data,
        out_dir,
        train,
        tests,
        chosen,
        TrainConfig(**tc_kw),
        log=lambda s: err.print(s, highlight=False),
        lr_by_method=lr_by_method,
        model_overrides={"memory": memory} if memory != "paper" else None,
    )
    err.print(f"wrote {out_dir / 'bench.md'} and {out_dir / 'bench.json'}")
    return res


@app.command("run")
def run(
    data: Annotated[Path, typer.Option(help="any mmHRI dataset (generated, imported, recorded)")],
    train: Annotated[str, typer.Option(help="the split to train on ('a+b': a union)")],
    test: Annotated[str, typer.Option(help="comma-separated splits to score on")],
    methods: Annotated[
        str, typer.Option(help="comma-separated: radhar, waveman, drp-mssm, drp-fusion, rpc-mssm, rpc-pose")
    ] = "radhar,rpc-mssm",
    out_dir: Annotated[
        Path, typer.Option("-o", "--out-dir", help="bench.md, bench.json and a checkpoint a method")
    ] = Path("bench"),
    epochs: BenchEpochs = 10,
    lr: BenchLr = 1e-4,
    batch: Annotated[int, typer.Option(help="frames per batch")] = 64,
    seed: Annotated[int, typer.Option(help="seed")] = 0,
    max_steps: BenchMaxSteps = None,
    memory: BenchMemory = "paper",
) -> None:
    """Train methods on one split of any dataset and score them on others: ACC, per-class recall and
    confusion per method and split. Resumable: rerun the same command to continue."""
    tc_kw = {"epochs": epochs, "lr": lr, "batch_frames": batch, "seed": seed, "max_steps_per_epoch": max_steps}
    _run_bench(data, out_dir, train, test, methods, tc_kw, memory=memory)


@app.command("radhar")
def radhar(
    data: Annotated[Path, typer.Option(help="RadHAR converted by `mmhri data import-radhar`")],
    out_dir: Annotated[Path, typer.Option("-o", "--out-dir")] = Path("radhar-bench"),
    epochs: BenchEpochs = 10,
    lr: Annotated[
        float | None, typer.Option(help="one learning rate for every method (default: each its own recipe's)")
    ] = None,
    seed: Annotated[int, typer.Option(help="seed")] = 0,
    max_steps: BenchMaxSteps = None,
    train: Annotated[str, typer.Option(help="training split")] = "train",
    test: Annotated[str, typer.Option(help="comma-separated test splits")] = "test",
    memory: BenchMemory = "paper",
) -> None:
    """Real radar data: RadHAR's network and the RPC stream + MSSM on RadHAR (the preset of `bench run`),
    each at the preset's learning rate, 1e-3 for both: RadHAR's network's (its authors' code), and the
    one the RPC stream measured best on RadHAR (96.0 % against 66.5 % at the paper's 1e-4)."""
    from mmhri.perception.split_bench import RADHAR_PRESET, RADHAR_PUBLISHED_ACC

    tc_kw = {"epochs": epochs, "lr": lr or 1e-4, "batch_frames": 64, "seed": seed, "max_steps_per_epoch": max_steps}
    methods = ",".join(RADHAR_PRESET["methods"])
    res = _run_bench(data, out_dir, train, test, methods, tc_kw, None if lr else RADHAR_PRESET["lr"], memory)
    for name, r in res["methods"].items():
        for split in test.split(","):
            if split in r:
                err.print(
                    f"{name} on {split}: ACC {r[split]['ACC']:.1%} (published RadHAR: {RADHAR_PUBLISHED_ACC:.2%})"
                )
