"""The `promod` command line: parses, calls the library, prints.

Every command with figures has `--json` (one JSON document on stdout, nothing else); without it
the figures come as a table. Errors a user can cause are one line on stderr and exit code 2.
"""

from __future__ import annotations

import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table
from typer.core import TyperGroup

try:  # typer ≥ 0.23 vendors click
    from typer._click import exceptions as _click_errors
except ImportError:  # pragma: no cover - typer on click
    from click import exceptions as _click_errors

from promod._io import dumps_json, terminate_as_interrupt
from promod.errors import ConfigError, PromodError


class _PromodGroup(TyperGroup):
    """The top command: SIGTERM runs the same cleanup as Ctrl-C, and an option error (bad value,
    missing or unknown option) is one line ``promod: error: ...`` on stderr, exit code 2."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode, **extra)
        try:
            with terminate_as_interrupt():
                code = super().main(args, prog_name, complete_var, False, **extra)
        except _click_errors.NoArgsIsHelpError as exc:
            exc.show()  # the help text, as promod with no command has always printed
            sys.exit(exc.exit_code)
        except _click_errors.ClickException as exc:
            where = exc.ctx.command_path if getattr(exc, "ctx", None) else "promod"
            message = " ".join(exc.format_message().split())
            sys.stderr.write(f"promod: error: {message} (see '{where} --help')\n")
            sys.exit(exc.exit_code)
        except typer.Abort:
            sys.stderr.write("promod: aborted\n")
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)


app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__.splitlines()[0], cls=_PromodGroup)
track_app = typer.Typer(no_args_is_help=True, help="Circuits: the built-in library and CSV files.")
vehicle_app = typer.Typer(no_args_is_help=True, help="Vehicle presets and their envelope.")
demos_app = typer.Typer(no_args_is_help=True, help="Demonstration datasets: import and inspect.")
models_app = typer.Typer(no_args_is_help=True, help="ProMoD model bundles.")
app.add_typer(track_app, name="track")
app.add_typer(vehicle_app, name="vehicle")
app.add_typer(demos_app, name="demos")
app.add_typer(models_app, name="models")

_out = Console()
_err = Console(stderr=True)

JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON document instead of a table.")]
PresetOpt = Annotated[str, typer.Option(help="Vehicle preset name.")]
SeedOpt = Annotated[int, typer.Option(min=0, help="Seed of the run's random generator.")]

# library wording → the flag a CLI user has (library messages name library arguments)
_FLAG_WORDS = {
    "pass overwrite=True": "pass --overwrite",
    "; lower the margin": "; the command keeps the lines' default margin to each edge: use a wider circuit "
    "(the library's margin= argument goes lower)",
}


def _as_cli_message(text: str) -> str:
    for lib, flag in _FLAG_WORDS.items():
        text = text.replace(lib, flag)
    return " ".join(text.split())  # one line, always


@contextmanager
def _user_errors():
    """Turn a PromodError into one line on stderr and exit code 2."""
    try:
        yield
    except PromodError as exc:
        _err.print(f"promod: error: {_as_cli_message(str(exc))}", markup=False, highlight=False, soft_wrap=True)
        raise typer.Exit(2) from None


def _progress(as_json: bool):
    """A transient progress bar on stderr (none with --json or when stderr is not a terminal)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TimeElapsedColumn(),
        console=_err,
        transient=True,
        disable=as_json or not _err.is_terminal,
    )


def _emit(data: Any, as_json: bool, title: str = "") -> None:
    if as_json:
        sys.stdout.write(dumps_json(data, indent=2) + "\n")  # strict: NaN is null
        return
    _out.print(_as_table(data, title))


def _as_table(data: Any, title: str) -> Table:
    table = Table(title=title or None, show_header=True)
    if isinstance(data, list) and data and isinstance(data[0], dict):
        keys = list(data[0])
        for k in keys:
            table.add_column(str(k))
        for row in data:
            table.add_row(*(_cell(row.get(k)) for k in keys))
        return table
    table.add_column("field")
    table.add_column("value")
    for k, v in _flatten(data):
        table.add_row(k, _cell(v))
    return table


def _flatten(data: Any, prefix: str = "") -> list[tuple[str, Any]]:
    if isinstance(data, dict):
        out: list[tuple[str, Any]] = []
        for k, v in data.items():
            out += _flatten(v, f"{prefix}{k}." if isinstance(v, dict) else f"{prefix}{k}")
        return out
    return [(prefix.rstrip("."), data)]


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.1f}"
    if isinstance(v, list):
        return ", ".join(_cell(x) for x in v)
    return "" if v is None else str(v)


@track_app.command("list")
def track_list(as_json: JsonOpt = False) -> None:
    """List the built-in generated circuits."""
    from promod.track import builtin, builtin_names, track_info

    with _user_errors():
        rows = [track_info(builtin(name)) for name in builtin_names()]
        _emit(rows, as_json, "built-in circuits")


@track_app.command("info")
def track_info_cmd(
    track: Annotated[str, typer.Argument(help="Built-in circuit name or TUMFTM CSV path.")],
    as_json: JsonOpt = False,
) -> None:
    """Length, width range and maximum curvature of a circuit."""
    from promod.track import load_track, track_info

    with _user_errors():
        _emit(track_info(load_track(track)), as_json, track)


@vehicle_app.command("envelope")
def vehicle_envelope(preset: PresetOpt = "av21", as_json: JsonOpt = False) -> None:
    """Top speed, braking and lateral limits of a preset's GGV envelope."""
    from promod.lapsim.envelope import vehicle_summary
    from promod.vehicle import load_preset

    with _user_errors():
        _emit(vehicle_summary(load_preset(preset)), as_json, f"envelope of {preset}")


@demos_app.command("generate")
def demos_generate(
    out: Annotated[Path, typer.Option(help="Dataset directory to write.")],
    drivers: Annotated[str, typer.Option(help="Comma-separated reference personas.")] = "",
    tracks: Annotated[str, typer.Option(help="Comma-separated circuits (names or CSVs).")] = "",
    laps: Annotated[int, typer.Option(min=1, help="Laps per driver and track.")] = 25,
    preset: PresetOpt = "av21",
    seed: SeedOpt = 0,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing dataset.")] = False,
    disturbance: Annotated[
        float, typer.Option(min=0.0, help="Steering disturbance [rad] the drivers correct (policy training data).")
    ] = 0.0,
    pedal_disturbance: Annotated[
        float,
        typer.Option(min=0.0, max=0.5, help="Relative pedal-gain disturbance the drivers correct (speed errors)."),
    ] = 0.0,
    as_json: JsonOpt = False,
) -> None:
    """Record reference drivers' laps as a demonstration dataset (default: all personas, all
    built-in circuits)."""
    from promod.data.store import check_dataset_target
    from promod.drivers.personas import persona_names
    from promod.track import builtin_names
    from promod.workflows.record_demos import generate_demonstrations

    with _user_errors(), _progress(as_json) as bar:
        check_dataset_target(out, overwrite)  # refuse before any simulation
        task = bar.add_task("demonstrations", total=1.0)
        result = generate_demonstrations(
            out,
            drivers=_names(drivers) or list(persona_names()),
            tracks=_names(tracks) or builtin_names(),
            laps=laps,
            preset=preset,
            seed=seed,
            overwrite=overwrite,
            disturbance=disturbance,
            pedal_disturbance=pedal_disturbance,
            progress=lambda label, f: bar.update(task, description=label, completed=f),
        )
    _emit(result, as_json, "demonstrations")


def _names(csv: str) -> list[str]:
    return [x.strip() for x in csv.split(",") if x.strip()]


MAX_DRIVE_LAPS = 1000  # one run keeps every lap's trace in memory: about 1.5 MB a lap at 50 Hz


def _check_drive_size(laps: int, batch: int) -> None:
    if laps * batch > MAX_DRIVE_LAPS:
        raise ConfigError(
            f"--laps {laps} × --batch {batch} = {laps * batch} laps is more than the {MAX_DRIVE_LAPS} "
            f"one run keeps in memory (about 1.5 MB of trace a lap); drive at most {MAX_DRIVE_LAPS} "
            "laps a run and run several"
        )


@demos_app.command("dagger")
def demos_dagger(
    out: Annotated[Path, typer.Option(help="Dataset directory to write.")],
    demos: Annotated[Path, typer.Option(help="The reference driver's demonstrations (target trajectories).")],
    model: Annotated[str, typer.Option(help="Model that drives: a bundle, an ensemble or a shipped name.")] = "",
    tracks: Annotated[str, typer.Option(help="Comma-separated tracks of the demonstrations.")] = "",
    laps: Annotated[int, typer.Option(min=1, help="Laps per track.")] = 20,
    expert_share: Annotated[
        float, typer.Option(min=0.0, max=1.0, help="Share of the reference driver's inputs blended into the model's.")
    ] = 0.3,
    teacher: Annotated[
        str,
        typer.Option(
            help="Who labels: reference (the reference driver) or baseline (the baseline controller "
            "on the mean target line; no driver asked)."
        ),
    ] = "reference",
    track_file: Annotated[list[str], typer.Option(help="CSV of a track not built in.")] = [],  # noqa: B006
    preset: PresetOpt = "av21",
    seed: SeedOpt = 0,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing dataset.")] = False,
    as_json: JsonOpt = False,
) -> None:
    """Record DAgger laps: a trained model drives, its reference driver's commands in the
    states it reaches are the labels (add them to training with a second --demos)."""
    from promod.data import Dataset
    from promod.data.store import check_dataset_target
    from promod.model.library import resolve_model
    from promod.workflows.dagger import generate_dagger

    with _user_errors(), _progress(as_json) as bar:
        check_dataset_target(out, overwrite)  # refuse before any simulation
        task = bar.add_task("DAgger laps", total=1.0)
        result = generate_dagger(
            out,
            model=resolve_model(model or None),
            demos=demos,
            tracks=_names(tracks) or Dataset.open(demos).tracks,
            laps=laps,
            expert_share=expert_share,
            preset=preset,
            seed=seed,
            track_files=track_file,
            overwrite=overwrite,
            progress=lambda label, f: bar.update(task, description=label, completed=f),
            teacher=teacher,
        )
    _emit(result, as_json, "DAgger laps")


@demos_app.command("info")
def demos_info(
    dataset: Annotated[Path, typer.Argument(help="Dataset directory.")],
    as_json: JsonOpt = False,
) -> None:
    """Drivers, tracks, lap counts and lap-time statistics of a dataset."""
    from promod.data import dataset_info

    with _user_errors():
        _emit(dataset_info(dataset), as_json, str(dataset))


@demos_app.command("strip-aims")
def demos_strip_aims(
    dataset: Annotated[Path, typer.Argument(help="Dataset directory (a reference driver's laps).")],
    out: Annotated[Path, typer.Option(help="Dataset directory to write.")],
    overwrite: Annotated[bool, typer.Option(help="Replace an existing dataset.")] = False,
    as_json: JsonOpt = False,
) -> None:
    """Copy a dataset with its recorded aims emptied, as if imported from a log: targets and
    training features then use the driven paths."""
    from promod.data.without_aims import strip_aims

    with _user_errors():
        _emit(strip_aims(dataset, out, overwrite=overwrite), as_json, f"{dataset} without aims")


@demos_app.command("import")
def demos_import(
    file: Annotated[Path, typer.Argument(help="Telemetry log: CSV or ASAM MDF 4.")],
    mapping: Annotated[Path, typer.Option(help="TOML mapping of the log's channels.")],
    out: Annotated[Path, typer.Option(help="Dataset directory to write.")],
    track: Annotated[str, typer.Option(help="Circuit for Frenet (s, n): name or CSV.")] = "",
    overwrite: Annotated[bool, typer.Option(help="Replace an existing dataset.")] = False,
    as_json: JsonOpt = False,
) -> None:
    """Import a real telemetry log into a demonstration dataset."""
    from promod.data import import_log
    from promod.data.store import check_dataset_target
    from promod.track import load_track

    with _user_errors():
        check_dataset_target(out, overwrite)  # refuse before reading the log
        circuit = load_track(track) if track else None
        result = import_log(file, mapping, out, track=circuit, overwrite=overwrite)
        _emit(result, as_json, f"imported {file.name}")


@app.command()
def laptime(
    track: Annotated[str, typer.Argument(help="Built-in circuit name or TUMFTM CSV path.")],
    preset: PresetOpt = "av21",
    method: Annotated[str, typer.Option(help="Line: centreline, mincurv or elastic.")] = "mincurv",
    as_json: JsonOpt = False,
) -> None:
    """Quasi-steady-state lap-time estimate on a line (the racing line, or the circuit's
    centreline) with the full envelope."""
    from promod.track import load_track
    from promod.vehicle import load_preset
    from promod.workflows.runs import lap_time_summary

    with _user_errors():
        _emit(lap_time_summary(load_track(track), load_preset(preset), method=method), as_json)


@app.command()
def line(
    track: Annotated[str, typer.Argument(help="Built-in circuit name or TUMFTM CSV path.")],
    out: Annotated[Path, typer.Option(help="CSV file to write (x_m,y_m rows).")],
    method: Annotated[str, typer.Option(help="mincurv or elastic.")] = "mincurv",
    as_json: JsonOpt = False,
) -> None:
    """Compute a driving line and write it as x_m,y_m rows."""
    from promod.track import load_track
    from promod.workflows.runs import write_line

    with _user_errors():
        _emit(write_line(load_track(track), out, method=method), as_json)


@app.command()
def drive(
    track: Annotated[str, typer.Argument(help="Built-in circuit name or TUMFTM CSV path.")],
    driver: Annotated[
        str, typer.Option(help="Driver: baseline, or promod (generalizes and warms up first without --target).")
    ] = "baseline",
    laps: Annotated[int, typer.Option(min=1, help="Laps per car.")] = 3,
    batch: Annotated[int, typer.Option(min=1, help="Cars driven at once.")] = 1,
    preset: PresetOpt = "av21",
    seed: Annotated[
        int,
        typer.Option(
            min=0,
            help="Seed of the run's random generator ("
            "the baseline driver is deterministic: the seed changes nothing there).",
        ),
    ] = 0,
    vehicle_fmu: Annotated[
        Path | None,
        typer.Option(
            help="Drive this FMI 2/3 co-simulation FMU instead of the preset's car, with any driver "
            "(needs --fmu-mapping; the preset still gives the envelope the speeds are planned on)."
        ),
    ] = None,
    fmu_mapping: Annotated[
        Path | None, typer.Option(help="TOML mapping of the FMU's variables to promod's inputs and states.")
    ] = None,
    warmup_laps: Annotated[
        int, typer.Option(min=1, help="Most warm-up laps of promod when it generalizes first.")
    ] = 12,
    target: Annotated[
        Path | None,
        typer.Option(
            help="ProMoD drives this target: a `promod generalize` directory (with --driver promod), "
            "a target .npz or a `promod adapt` directory."
        ),
    ] = None,
    model: Annotated[str, typer.Option(help="ProMoD model with --target: bundle or shipped name.")] = "",
    as_json: JsonOpt = False,
) -> None:
    """Drive laps in closed loop and report lap times and failures."""
    from promod.track import load_track
    from promod.vehicle import load_preset
    from promod.workflows.runs import drive_laps, lap_summary

    with _user_errors():
        _check_drive_size(laps, batch)
        circuit, params = load_track(track), load_preset(preset)
        vehicle = None
        if vehicle_fmu is not None or fmu_mapping is not None:
            from promod.errors import ConfigError
            from promod.vehicle.fmu import FmuVehicle

            if vehicle_fmu is None or fmu_mapping is None:
                raise ConfigError("--vehicle-fmu and --fmu-mapping go together: give both")
            vehicle = FmuVehicle(vehicle_fmu, fmu_mapping)
        try:
            if driver == "promod" or target is not None:
                from promod.workflows.promod_drive import drive_promod

                driver = "promod"  # a --target is ProMoD's
                summary = drive_promod(
                    circuit,
                    params,
                    model=model or None,
                    target=target,
                    laps=laps,
                    batch=batch,
                    seed=seed,
                    warmup_laps=warmup_laps,
                    vehicle=vehicle,
                )
            else:
                _, result = drive_laps(
                    circuit, params, driver=driver, laps=laps, batch=batch, seed=seed, vehicle=vehicle
                )
                summary = {"laps": [lap_summary(lap) for car in result for lap in car]}
        finally:
            if vehicle is not None:
                vehicle.close()
        if as_json:
            _emit(summary, True)
        else:
            _emit(summary["laps"], False, f"{driver} on {track}")
            if summary.get("warmup"):
                _emit(summary["warmup"], False, "warm-up")


@app.command()
def train(
    demos: Annotated[
        list[Path], typer.Option(help="Demonstration dataset directory; repeat to add more laps (DAgger rounds).")
    ],
    driver: Annotated[str, typer.Option(help="Driver whose laps to learn.")],
    out: Annotated[Path, typer.Option(help="Model bundle directory to write.")],
    tracks: Annotated[str, typer.Option(help="Comma-separated tracks (default: all).")] = "",
    holdout: Annotated[str, typer.Option(help="Comma-separated tracks left out.")] = "",
    track_file: Annotated[list[str], typer.Option(help="CSV of a track not built in.")] = [],  # noqa: B006
    config: Annotated[Path | None, typer.Option(help="TOML with PolicyConfig fields.")] = None,
    max_epochs: Annotated[int | None, typer.Option(min=1, help="Epoch limit.")] = None,
    time_limit: Annotated[float | None, typer.Option(help="Training time limit [s].")] = None,
    seed: Annotated[int | None, typer.Option(min=0, help="Seed of the split, weights and windows.")] = None,
    aimless_line: Annotated[
        str, typer.Option(help="Laps without recorded aims (logs) learnt against: own (each lap's path) or mean.")
    ] = "own",
    overwrite: Annotated[bool, typer.Option(help="Replace an existing bundle.")] = False,
    as_json: JsonOpt = False,
) -> None:
    """Train a driver's ProMoD policy on demonstrations (resumes an interrupted run)."""
    from promod.model.bundle import check_bundle_target
    from promod.model.policy import PolicyConfig
    from promod.workflows.training import train_driver

    with _user_errors():
        check_bundle_target(out, overwrite)  # refuse before any training
        cfg = PolicyConfig.from_toml(config) if config is not None else PolicyConfig()
        limits = {
            k: v for k, v in (("max_epochs", max_epochs), ("time_limit_s", time_limit), ("seed", seed)) if v is not None
        }
        if limits:
            cfg = PolicyConfig.from_dict(cfg.model_dump() | limits)
        with _progress(as_json) as bar:
            task = bar.add_task("features", total=cfg.max_epochs)

            def epoch(e: int, tl: float, vl: float) -> None:
                bar.update(task, completed=e, description=f"epoch {e}: train {tl:.4f} val {vl:.4f}")

            result = train_driver(
                demos,
                driver,
                out,
                tracks=_names(tracks) or None,
                holdout=_names(holdout),
                config=cfg,
                track_files=track_file,
                overwrite=overwrite,
                progress=epoch,
                aimless_line=aimless_line,
            )
    _emit(result, as_json, f"training {driver}")


@models_app.command("list")
def models_list(as_json: JsonOpt = False) -> None:
    """The model bundles shipped with promod (the first is the default)."""
    from promod.model.library import shipped_models

    with _user_errors():
        _emit(shipped_models(), as_json, "models")


@app.command()
def evaluate(
    demos: Annotated[Path, typer.Option(help="Demonstrations of the reference driver.")],
    tracks: Annotated[str, typer.Option(help="Comma-separated tracks of the dataset.")],
    model: Annotated[str, typer.Option(help="Bundle directory or shipped model name.")] = "",
    laps: Annotated[int, typer.Option(min=1, help="Laps per track.")] = 16,
    track_file: Annotated[list[str], typer.Option(help="CSV of a track not built in.")] = [],  # noqa: B006
    report: Annotated[Path | None, typer.Option(help="Directory for report.html.")] = None,
    preset: PresetOpt = "av21",
    seed: SeedOpt = 0,
    target: Annotated[
        list[Path],
        typer.Option(help="Adapted or saved target of a track (.npz or `promod adapt` directory); repeat per track."),
    ] = [],  # noqa: B006
    generalize: Annotated[
        bool,
        typer.Option(
            "--generalize", help="Held out: targets from track generalization, the demonstrations only score."
        ),
    ] = False,
    as_json: JsonOpt = False,
) -> None:
    """ProMoD against the reference driver on each track: completion, lap times, lines, actions."""
    from promod.evaluate.promod_eval import evaluate_model
    from promod.model.library import resolve_model

    with _user_errors(), _progress(as_json) as bar:
        bar.add_task(f"evaluating on {tracks}" + (" (held out: generalize, warm up)" if generalize else ""), total=None)
        if generalize:
            from promod.evaluate.generalized import evaluate_generalized

            result = evaluate_generalized(
                resolve_model(model or None),
                demos,
                tracks=_names(tracks),
                laps=laps,
                seed=seed,
                preset=preset,
                track_files=track_file,
                report=report,
            )
        else:
            result = evaluate_model(
                resolve_model(model or None),
                demos,
                tracks=_names(tracks),
                laps=laps,
                seed=seed,
                preset=preset,
                track_files=track_file,
                report=report,
                targets=target,
            )
    if as_json:
        _emit(result, True)
    else:
        _emit(
            [
                {"track": k, **{f: v for f, v in r.items() if f not in ("action_similarity", "warmup", "failures")}}
                for k, r in result.items()
            ],
            False,
            "ProMoD evaluation",
        )


@app.command()
def bench(
    as_json: JsonOpt = False,
    quick: Annotated[bool, typer.Option(help="Fewer repetitions and circuits.")] = False,
) -> None:
    """Speed benchmarks: vehicle kernel, closed loop, QSS, racing lines."""
    from promod.workflows.bench import run_benchmarks

    with _user_errors():
        _emit(run_benchmarks(quick=quick), as_json, "benchmarks")


@app.command()
def demo(
    out: Annotated[Path, typer.Option(help="Directory for report.html and summary.json.")] = Path("demo_out"),
    track: Annotated[
        str, typer.Option(help="Built-in circuit name or CSV path (default: one the shipped model never trained on).")
    ] = "",
    preset: PresetOpt = "av21",
    laps: Annotated[int, typer.Option(min=1, max=64, help="ProMoD's final laps (and as many before adaptation).")] = 12,
    iterations: Annotated[int, typer.Option(min=1, help="Most adaptation iterations.")] = 10,
    seed: SeedOpt = 0,
    as_json: JsonOpt = False,
) -> None:
    """The main job: ProMoD meets a circuit it has never seen (shipped model), predicts its line,
    warms up, adapts lap by lap and races against the reference driver; an HTML report."""
    from promod.workflows.demo import run_demo

    with _user_errors():
        summary = run_demo(
            out,
            track=track or None,
            preset=preset,
            laps=laps,
            iterations=iterations,
            seed=seed,
            console=_err,
            quiet=as_json,
        )
    if as_json:
        _emit(summary, True)
        return
    st = summary["story"]
    ratio = st["final_lap_time_ratio"]
    _out.print(f"report: {out / 'report.html'}")
    _out.print(f"summary: {out / 'summary.json'}")
    _out.print(
        f"{st['track']} ({'in' if st['in_training'] else 'not in'} training): {st['warmup_laps']} warm-up laps, "
        f"first complete adaptation iteration {st['first_complete_iteration']}, final laps completed "
        f"{st['final_completed_pct']:.0f} %, median / reference median "
        f"{'–' if ratio is None else f'{ratio:.4f}'}"
    )


# --------------------------------------------------------------- track generalization (Algorithm 1)


@app.command()
def adapt(
    track: Annotated[str, typer.Argument(help="Built-in circuit name or TUMFTM CSV path.")],
    out: Annotated[Path, typer.Option(help="Adaptation artifact directory to write.")],
    iterations: Annotated[int, typer.Option(min=1, help="Laps (iterations) to adapt at most.")] = 10,
    model: Annotated[str, typer.Option(help="Bundle directory or shipped model name.")] = "",
    target: Annotated[
        Path | None, typer.Option(help="Start target: a target .npz or an adaptation directory (resumed).")
    ] = None,
    demos: Annotated[
        Path | None, typer.Option(help="Start from the target fitted on these demonstrations of the model's driver.")
    ] = None,
    preset: PresetOpt = "av21",
    seed: SeedOpt = 0,
    report: Annotated[Path | None, typer.Option(help="Directory for the adaptation report.")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Feature adaptation (Algorithm 2): adapt the target lap by lap until ProMoD completes
    laps, then faster (without --target/--demos it starts from track generalization and its
    warm-up, at the share the warm-up kept)."""
    from promod.adapt.run import run_adaptation
    from promod.model.library import resolve_model
    from promod.track import load_track

    with _user_errors(), _progress(as_json) as bar:
        task = bar.add_task("adaptation", total=iterations)

        def step(i: int, rec) -> None:
            what = "completed" if rec.completed else f"{rec.failure} at {rec.failure_s_m or 0:.0f} m"
            bar.update(task, advance=1, description=f"iteration {i}: {what}")

        result = run_adaptation(
            load_track(track),
            model=resolve_model(model or None),
            out=out,
            iterations=iterations,
            preset=preset,
            target=target,
            demos=demos,
            seed=seed,
            track_spec=track,
            progress=step,
        )
        if report is not None:
            from promod.evaluate.adaptation import write_adaptation_report

            write_adaptation_report(report, [out])
    if as_json:
        _emit(result, True)
    else:
        _emit(
            [
                {k: v for k, v in r.items() if k != "observations"}
                | {"observations": [f"{o['kind']}@{o['s_m']:.0f}" for o in r["observations"]]}
                for r in result["iterations"]
            ],
            False,
            f"adaptation on {track}",
        )
        _emit({k: v for k, v in result.items() if k != "iterations"}, False)


# --------------------------------------------------------------- track generalization (Algorithm 1)


@app.command()
def generalize(
    track: Annotated[str, typer.Argument(help="Built-in circuit name or TUMFTM CSV path.")],
    out: Annotated[Path, typer.Option(help="Directory to write the predicted target into.")],
    model: Annotated[str, typer.Option(help="Model whose experience to use: bundle, ensemble or shipped name.")] = "",
    samples: Annotated[int, typer.Option(min=2, help="Lines sampled from the predicted distribution.")] = 32,
    envelope_fraction: Annotated[
        float | None,
        typer.Option(min=0.1, max=1.5, help="Share of the envelope for the speeds (default: the driver's own)."),
    ] = None,
    preset: PresetOpt = "av21",
    seed: SeedOpt = 0,
    as_json: JsonOpt = False,
) -> None:
    """Track generalization (Algorithm 1): the driver's target trajectory on a circuit from its
    boundaries and the model's experience elsewhere, for `promod drive --target`."""
    from promod.track import load_track
    from promod.vehicle import load_preset
    from promod.workflows.promod_drive import generalize_to_dir

    with _user_errors(), _progress(as_json) as bar:
        bar.add_task(f"generalizing {track}: {samples} lines", total=None)
        circuit = load_track(track)
        gen, summary = generalize_to_dir(
            circuit,
            load_preset(preset),
            out,
            model=model or None,
            samples=samples,
            seed=seed,
            envelope_fraction=envelope_fraction,
        )
        from promod.evaluate.generalized import write_generalization_figures

        write_generalization_figures(out, circuit, gen)
    if as_json:
        _emit(summary, True)
    else:
        _emit({k: v for k, v in summary.items() if k != "matches"}, False, f"generalized {track}")


@models_app.command("experience")
def models_experience(
    demos: Annotated[Path, typer.Option(help="The driver's demonstrations on the model's training tracks.")],
    model: Annotated[str, typer.Option(help="Model to store the experience with: bundle, ensemble or name.")] = "",
    driver: Annotated[str, typer.Option(help="Driver (default: the model's).")] = "",
    tracks: Annotated[str, typer.Option(help="Comma-separated tracks (default: the model's).")] = "",
    track_file: Annotated[list[str], typer.Option(help="CSV of a track not built in.")] = [],  # noqa: B006
    preset: PresetOpt = "av21",
    as_json: JsonOpt = False,
) -> None:
    """Build a model's track-generalization experience (BuildProMP per known track) and store it
    beside the model."""
    from promod.generalize.experience import experience_for_model
    from promod.generalize.speed import vehicle_envelope
    from promod.model.library import resolve_model
    from promod.vehicle import load_preset

    with _user_errors():
        result = experience_for_model(
            resolve_model(model or None),
            demos,
            driver=driver or None,
            tracks=_names(tracks) or None,
            track_files=track_file,
            envelope=vehicle_envelope(load_preset(preset)),
        )
    _emit(result, as_json, "experience")


# --- circuits from driven laps, target trajectories from real laps (issue 14) ---------------

target_app = typer.Typer(no_args_is_help=True, help="Target trajectories fitted on a driver's laps.")
app.add_typer(target_app, name="target")


@track_app.command("from-laps")
def track_from_laps(
    dataset: Annotated[Path, typer.Argument(help="Dataset of completed laps of one circuit.")],
    out: Annotated[Path, typer.Option(help="TUMFTM CSV to write.")],
    width_m: Annotated[
        float | None, typer.Option(min=0.5, help="Track width (default: the laps' spread plus a margin).")
    ] = None,
    margin_m: Annotated[float, typer.Option(min=0.0, help="Margin each side of the estimated width.")] = 2.0,
    track: Annotated[str, typer.Option(help="Which circuit of the dataset (default: its only one).")] = "",
    centre: Annotated[
        str,
        typer.Option(
            help="Reference line: mean-path (the line driven), road (the middle of a road --width-m wide "
            "of which the laps are the racing line), auto (road with --width-m, else mean-path)."
        ),
    ] = "auto",
    as_json: JsonOpt = False,
) -> None:
    """Build a circuit from driven laps: with --width-m the middle of the road that their mean
    path implies (a minimum-curvature racing line within the road) is the reference line, without
    it their mean path (the line driven), the width then from their spread."""
    from promod.data.circuit_from_laps import write_circuit_from_laps

    with _user_errors():
        res = write_circuit_from_laps(
            dataset, out, track=track or None, width_m=width_m, margin_m=margin_m, centre=centre
        )
        _emit(res, as_json, f"circuit from {dataset}")


@target_app.command("fit")
def target_fit(
    demos: Annotated[Path, typer.Option(help="Dataset of the driver's laps.")],
    track: Annotated[str, typer.Option(help="Built-in circuit name or TUMFTM CSV path.")],
    out: Annotated[Path, typer.Option(help="Target file to write (.npz; a .laps.json beside it).")],
    driver: Annotated[str, typer.Option(help="Driver (default: the only one on the track).")] = "",
    holdout_laps: Annotated[int, typer.Option(min=0, help="Leave out the last K laps (for target check).")] = 0,
    driven: Annotated[bool, typer.Option(help="Fit on the paths driven even where laps recorded an aim.")] = False,
    as_json: JsonOpt = False,
) -> None:
    """Fit a driver's Global Target Trajectory on its completed laps of a circuit."""
    from promod.evaluate.target_check import fit_target_file

    with _user_errors():
        res = fit_target_file(demos, track, out, driver=driver or None, holdout_laps=holdout_laps, driven=driven)
        _emit(res, as_json, f"target on {res['track']}")


@target_app.command("check")
def target_check_cmd(
    file: Annotated[Path, typer.Argument(help="Target file written by promod target fit.")],
    demos: Annotated[Path, typer.Option(help="Dataset holding the held-out laps.")],
    holdout_laps: Annotated[int, typer.Option(min=1, help="Score the last K completed laps (not fitted on).")],
    track: Annotated[str, typer.Option(help="Circuit CSV when the track is not built in.")] = "",
    as_json: JsonOpt = False,
) -> None:
    """Share of held-out laps' points inside the target's 2σ corridor, and the corridor's σ."""
    from promod.evaluate.target_check import check_target_coverage

    with _user_errors():
        res = check_target_coverage(file, demos, holdout_laps=holdout_laps, track=track or None)
        _emit(res, as_json, f"target check on {res['track']}")


@app.command()
def sweep(
    setups: Annotated[Path, typer.Option(help="TOML of setups: a base preset plus overrides, and/or a grid.")],
    out: Annotated[Path, typer.Option(help="Sweep directory (results.parquet, plots); a rerun resumes it.")],
    track: Annotated[str, typer.Option(help="Built-in circuit name or TUMFTM CSV path.")],
    model: Annotated[str, typer.Option(help="ProMoD model: bundle, ensemble or shipped name.")] = "",
    laps: Annotated[int, typer.Option(min=1, help="Laps driven per setup.")] = 5,
    adapt: Annotated[int, typer.Option(min=0, help="Feature-adaptation iterations per setup first.")] = 0,
    demos: Annotated[
        Path | None, typer.Option(help="Demonstrations on the track for the target (default: generalize the track).")
    ] = None,
    target: Annotated[
        Path | None,
        typer.Option(help="A stored target instead (.npz, `promod adapt` or `promod generalize` directory)."),
    ] = None,
    address: Annotated[
        str | None,
        typer.Option(help="Ray cluster address (auto, HOST:PORT, ray://HOST:10001); default: a local process pool."),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(min=0, help="Pool processes (default: CPU count; 0: this process); with Ray, tasks in flight."),
    ] = None,
    seed: SeedOpt = 0,
    as_json: JsonOpt = False,
) -> None:
    """Drive every setup with ProMoD (on a pool or a Ray cluster) and plot lap time against setup."""
    from promod.sweep import load_setups, run_sweep, sweep_tasks

    with _user_errors(), _progress(as_json) as bar:
        spec = load_setups(setups)
        tasks = sweep_tasks(
            spec, model=model or None, track=track, laps=laps, adapt=adapt, seed=seed, demos=demos, target=target
        )
        task = bar.add_task("setups", total=len(tasks))
        result = run_sweep(
            tasks,
            out,
            swept=spec.swept,
            address=address,
            workers=workers,
            progress=lambda k, n: bar.update(task, completed=k, total=n),
        )
    if as_json:
        _emit(result, True)
    else:
        _emit(result["ranking"], False, f"setups on {track} ({result['run']} run, {result['skipped']} skipped)")


def main() -> None:  # pragma: no cover - console entry point
    app()
