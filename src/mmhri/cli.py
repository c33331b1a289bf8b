"""The `mmhri` command line. Every user error is one line on stderr and exit status 2."""

from __future__ import annotations

import sys
import warnings

import typer

from mmhri.commands import bench, data, demo, demos, live, perception, policy, radar, record, serve, sim, trials
from mmhri.errors import MmhriError

app = typer.Typer(
    help="mmHRI: radar-based human-robot interaction.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)
app.add_typer(radar.app, name="radar")
app.add_typer(sim.app, name="sim")
app.add_typer(data.app, name="data")
app.add_typer(bench.app, name="bench")
app.add_typer(demos.app, name="demos")
app.add_typer(policy.app, name="policy")
app.command("demo")(demo.demo)
app.command("train")(perception.train_cmd)
app.command("train-track")(perception.train_track_cmd)
app.command("evaluate")(perception.evaluate_cmd)
app.command("average")(perception.average_cmd)
app.command("calibrate")(perception.calibrate_cmd)
app.command("serve")(serve.serve)
app.command("trials")(trials.trials)
app.command("live")(live.live)
app.command("record")(record.record)


def main() -> None:
    def one_line_warning(message, category, filename, lineno, file=None, line=None):
        print(f"mmhri: warning: {message}", file=sys.stderr)

    warnings.showwarning = one_line_warning
    try:
        app()
    except MmhriError as e:
        print(f"mmhri: error: {e}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("mmhri: interrupted", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
