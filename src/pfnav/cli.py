"""pfnav's command line: simulate, run, demo, config.

Bad input ends with one line on stderr (``pfnav: error: FILE, line N: …``) and exit status 2,
never a traceback.
"""

from __future__ import annotations

import csv
import os
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table as RichTable
from typer.core import TyperGroup
from typer.exceptions import TyperException

from pfnav import progress
from pfnav.config import ConfigError, DefaultWarning, PfnavConfig, dump_config, load_config
from pfnav.evaluate.outages import Outage
from pfnav.filters.particle import FilterDegeneracyError
from pfnav.io.tables import InputError, write_csv

EXIT_BAD_INPUT = 2
# what bad input raises on its way up; anything else is pfnav's own bug
BAD_INPUT = (InputError, ConfigError, FilterDegeneracyError, OSError, csv.Error, UnicodeError)


def _error_line(msg: str) -> int:
    # plain text, one line: rich would wrap a long path over several
    sys.stderr.write(f"pfnav: error: {' '.join(str(msg).split())}\n")
    return EXIT_BAD_INPUT


def _describe(e: BaseException) -> str:
    """One line for an exception that reached the command line."""
    if isinstance(e, OSError) and e.filename is not None:
        return f"{e.filename}: {e.strerror or e}"
    if isinstance(e, MemoryError):
        return "not enough memory for this run (fewer particles, or a shorter log?)"
    return str(e) or type(e).__name__


class OneErrorPath(TyperGroup):
    """Every command's one error path: a usage error (an option typer cannot read), bad
    input from any stage, and even a bug end as one line on stderr and exit status 2 —
    never a traceback (``PFNAV_TRACEBACK=1`` shows a bug's)."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        import warnings

        from pfnav.io.outdir import set_command_line

        set_command_line(sys.argv[1:] if args is None else args)
        # numpy's warnings (an overflow on the way to a refusal) are held back: an error is
        # its one line alone; a run that ends well shows them after its work
        with warnings.catch_warnings(record=True) as held:
            warnings.simplefilter("always")
            rv = self._main_once(args, prog_name, complete_var, **extra)
        if rv == 0 or os.environ.get("PFNAV_TRACEBACK"):
            for w in held:
                if issubclass(w.category, DefaultWarning):
                    sys.stderr.write(f"pfnav: warning: {w.message}\n")
                    continue
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        code = rv if isinstance(rv, int) else 0
        if standalone_mode:
            sys.exit(code)
        return code

    def _main_once(self, args, prog_name, complete_var, **extra) -> int:
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except typer.Abort:
            rv = 1
        except TyperException as e:
            if type(e).__name__ == "NoArgsIsHelpError":  # a bare command: its help
                typer.echo(e.ctx.get_help())
                rv = 0
            else:
                rv = _error_line(e.format_message())
        except (*BAD_INPUT, MemoryError) as e:
            rv = _error_line(_describe(e))
        except Exception as e:
            if os.environ.get("PFNAV_TRACEBACK"):
                raise
            rv = _error_line(
                f"internal error, not your input's fault ({type(e).__name__}: {e}); "
                "PFNAV_TRACEBACK=1 shows where"
            )
        return rv if isinstance(rv, int) else 0


app = typer.Typer(
    cls=OneErrorPath,
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    # help strings carry units in brackets ("[m]", "[s]"): plain text, not rich markup
    rich_markup_mode=None,
    help="Particle-filter fusion of MEMS inertial sensors with GNSS (Bistrovs & Kluga 2011): "
    "along the track (the paper's model) and in 3-D (strapdown).",
)
console = Console(markup=False)  # "[m]", "[s]" are units here, not markup


def say(text: str) -> None:
    """One line to the user, printed whole: a long path is never broken across lines where
    the console is narrow (a user copies it); tables keep the console's width."""
    console.print(text, soft_wrap=True)


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        sys.stdout.write(f"pfnav {version('pfnav')}\n")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="print the version"),
    ] = False,
) -> None:
    """Particle-filter fusion of MEMS inertial sensors with GNSS (Bistrovs & Kluga 2011),
    along the track (the paper's model) and in 3-D (strapdown)."""


def _fail(msg: str) -> None:
    _error_line(msg)
    raise typer.Exit(EXIT_BAD_INPUT)


def _load(config: Path | None, overrides: dict, scenario: str | None = None) -> PfnavConfig:
    """The file's settings, then the scenario's, then the command line's."""
    base: dict = {}
    if scenario is not None:
        from pfnav.montecarlo.scenarios import get_scenario

        try:
            base = dict(get_scenario(scenario).overrides)
        except ValueError as e:
            raise ConfigError(f"--scenario: {e}") from None
    base.update({k: v for k, v in overrides.items() if v is not None})
    return load_config(config, base, OPTION_OF)


# the command-line option behind each configuration key an option sets (its errors name it)
OPTION_OF = {
    "imu.format": "--imu-format",
    "gnss.format": "--gnss-format",
    "gnss.nav": "--nav",
    "filter.particles": "--particles",
    "filter.seed": "--seed",
    "filter.proposal": "--proposal",
    "simulation.duration_s": "--duration",
    "simulation3d.duration_s": "--duration",
}


def write_simulation(sim, out) -> None:
    """Write ``imu.csv``, ``gnss.csv`` and ``truth.csv`` of a simulated drive into ``out``: a
    folder (checked first: pfnav replaces only its own files, :mod:`pfnav.io.outdir`) or an
    :class:`~pfnav.io.outdir.OutputDir` planned for them."""
    from pfnav.io.outdir import OutputDir, plan_output
    from pfnav.sim import DRIVE_1D_FILES, SIMULATE_FAMILY

    od = out
    if not isinstance(od, OutputDir):
        od = plan_output(out, "simulate", DRIVE_1D_FILES, family=SIMULATE_FAMILY)
    cols = {"t": sim.imu_t, "acc_x": sim.acc_x}
    od.write_with("imu.csv", lambda p: write_csv(p, cols, fmt="%.10g"))
    cols = {"t": sim.gnss_t, "d": sim.gnss_d}
    od.write_with("gnss.csv", lambda p: write_csv(p, cols, fmt="%.10g"))
    od.write_with("truth.csv", lambda p: write_csv(p, sim.truth, fmt="%.10g"))
    if od is not out:
        od.remove_stale()


@app.command()
def simulate(
    out: Annotated[Path, typer.Option(help="output folder")],
    seed: Annotated[int, typer.Option(min=0, help="random seed of the drive")] = 1,
    duration: Annotated[float | None, typer.Option(help="drive length [s]")] = None,
    scenario: Annotated[
        str | None, typer.Option(help="paper | uniform-prior | heavy-tail-gps | large-scale-factor")
    ] = None,
    config: Annotated[Path | None, typer.Option(help="TOML configuration")] = None,
    model: Annotated[
        str | None,
        typer.Option(
            help="along-track (1-D, the paper's; the default) | strapdown (3-D: turns, hills; "
            "implied by --grade / --trajectory)"
        ),
    ] = None,
    grade: Annotated[
        str | None,
        typer.Option(help="3-D IMU grade: consumer | industrial | tactical (pfnav.sim.grades)"),
    ] = None,
    trajectory: Annotated[
        str | None, typer.Option(help="3-D trajectory of a --grade: highway | city | walk")
    ] = None,
    gnss_sigma_factor: Annotated[
        float | None,
        typer.Option(help="with --grade: the receiver reports its true sigmas x this [1]"),
    ] = None,
    gnss_velocity: Annotated[
        str | None,
        typer.Option(help="with --grade: ned | speed-course (no vertical velocity)"),
    ] = None,
    raw_nav: Annotated[
        Path | None,
        typer.Option(
            help="3-D: also the raw measurements (gnss.obs, RINEX 3) of the satellites this "
            "navigation file (RINEX, or a u-blox log's RXM-SFRBX) places; the drive is put "
            "at its time"
        ),
    ] = None,
    multipath: Annotated[
        list[str] | None,
        typer.Option(
            help="with --raw-nav: SAT:START:LENGTH:BIAS, a pseudorange bias [m] on a "
            "satellite for LENGTH s from START s; repeatable"
        ),
    ] = None,
) -> None:
    """Simulate a drive with an MTi-G-like IMU and GPS (1-D, or 3-D with the gyro), or a
    graded IMU on a highway, city or walking trajectory (3-D); with --raw-nav its raw
    measurements too."""
    from pfnav.io.outdir import plan_output
    from pfnav.sim import DRIVE_1D_FILES, DRIVE_3D_FILES, SIMULATE_FAMILY
    from pfnav.sim.drive1d import simulate as simulate_drive

    graded = grade is not None or trajectory is not None
    if (gnss_sigma_factor is not None or gnss_velocity is not None) and not graded:
        raise InputError("--gnss-sigma-factor / --gnss-velocity go with --grade / --trajectory")
    if multipath and raw_nav is None:
        raise InputError("--multipath goes with --raw-nav (it biases raw measurements)")
    model = model or ("strapdown" if graded or raw_nav is not None else "along-track")
    if raw_nav is not None and model != "strapdown":
        raise InputError(
            "--raw-nav simulates a 3-D drive's raw measurements: not with --model along-track"
        )
    if model not in ("along-track", "strapdown"):
        raise InputError(f"--model {model!r}: along-track or strapdown")
    if graded and model != "strapdown":
        raise InputError("--grade / --trajectory simulate a 3-D log: not with --model along-track")
    if model == "strapdown":
        from pfnav.sim.drive3d import simulate_drive_3d, stream_drive_3d, write_drive_3d

        if scenario is not None:
            raise InputError(
                "--scenario names an along-track simulation; not with --model strapdown"
            )
        opts, what = None, "--model strapdown"
        if graded:
            from pydantic import ValidationError

            from pfnav.sim.grades import graded_drive

            if config is not None:
                raise InputError(
                    "--grade / --trajectory set the whole simulation: not with --config"
                )
            grade, trajectory = grade or "consumer", trajectory or "city"
            try:
                sim3d, opts = graded_drive(
                    grade,
                    trajectory,
                    duration,
                    1.0 if gnss_sigma_factor is None else gnss_sigma_factor,
                    gnss_velocity or "ned",
                )
            except ValidationError as e:
                raise InputError(f"--duration: {e.errors()[0]['msg']}") from None
            except ValueError as e:
                raise InputError(str(e)) from None
            what = f"--grade {grade} --trajectory {trajectory}"
            if gnss_sigma_factor is not None:
                what += f" --gnss-sigma-factor {gnss_sigma_factor:g}"
            if gnss_velocity is not None:
                what += f" --gnss-velocity {gnss_velocity}"
        else:
            sim3d = _load(config, {"simulation3d.duration_s": duration}).simulation3d
        files = DRIVE_3D_FILES
        mps = []
        if raw_nav is not None:
            from pfnav.gnss import require_cssrlib
            from pfnav.gnss.ephemeris import decode_ubx_navigation, read_rinex_nav
            from pfnav.gnss.simulate import Multipath, nav_epoch
            from pfnav.io.text import check_input_file
            from pfnav.io.ubx import looks_like_ubx
            from pfnav.sim import RAW_3D_FILES

            require_cssrlib()
            check_input_file(raw_nav)
            mps = [Multipath.parse(m) for m in multipath or []]
            eph = (
                decode_ubx_navigation(raw_nav)
                if looks_like_ubx(raw_nav)
                else read_rinex_nav(raw_nav)
            )
            # the drive where the navigation data serve: its middle at their median epoch
            sim3d = sim3d.model_copy(
                update={"start_gpst_s": round(nav_epoch(eph) - sim3d.duration_s / 2.0)}
            )
            files = DRIVE_3D_FILES + RAW_3D_FILES
            what += f" --raw-nav {raw_nav.name}" + "".join(
                f" --multipath {m}" for m in multipath or []
            )
        od = plan_output(out, "simulate", files, (config, raw_nav), SIMULATE_FAMILY)
        raw_note = ""
        raw = None
        if raw_nav is not None:
            # simulated before anything is written: a multipath not in view is one line
            # and leaves the folder as it was (the raw measurements need the whole drive)
            from pfnav.sim.drive3d import raw_for_drive

            drive = simulate_drive_3d(sim3d, seed, opts)
            raw = raw_for_drive(drive, raw_nav, mps, seed)
            n = write_drive_3d(drive, od, what=what)
        else:  # a chunk at a time: the memory does not grow with the drive
            n = stream_drive_3d(sim3d, seed, od, opts, what=what)
        if raw is not None:
            from pfnav.gnss.simulate import write_rinex_obs

            obs, pos0 = raw
            od.write_with("gnss.obs", lambda p: write_rinex_obs(obs, p, pos0))
            raw_note = (
                f", gnss.obs ({obs.t_epoch.size} epochs, {len(obs)} measurements: "
                f"--gnss {out}/gnss.obs --gnss-format rinex-obs --nav {raw_nav})"
            )
        od.remove_stale()
        say(
            f"wrote {out}/imu.csv ({n['imu_samples']} samples), gnss.pos ({n['fixes']} fixes), "
            f"truth.pos, config.toml (the lever arm: run with --config {out}/config.toml)"
            f"{raw_note} — {sim3d.duration_s:g} s, seed {seed}" + (f", {what}" if graded else "")
        )
        return
    cfg = _load(config, {"simulation.duration_s": duration}, scenario)
    od = plan_output(out, "simulate", DRIVE_1D_FILES, (config,), SIMULATE_FAMILY)
    sim = simulate_drive(cfg.simulation, seed=seed)
    write_simulation(sim, od)
    od.remove_stale()
    say(
        f"wrote {out}/imu.csv ({sim.imu_t.size} samples), gnss.csv ({sim.gnss_t.size} fixes), "
        f"truth.csv — {cfg.simulation.duration_s:g} s, seed {seed}"
    )


def _summary_table(summary: dict) -> RichTable:
    """The run's summary for the console: the rows the HTML report shows too."""
    from pfnav.report.summary import summary_rows

    model = summary.get("model", "along-track")
    tab = RichTable(title=f"pfnav run: {model} model", caption=summary.get("model_reason"))
    tab.add_column("quantity")
    tab.add_column("value", justify="right")
    for label, value in summary_rows(summary):
        tab.add_row(label, value)
    return tab


@app.command()
def run(
    imu: Annotated[
        Path,
        typer.Option(
            help="IMU log: any --imu-format (time-tagged or generic CSV, Xsens, u-blox ESF), or "
            "pfnav's along-track CSV (t, acc_x)"
        ),
    ],
    gnss: Annotated[
        Path,
        typer.Option(
            help="GNSS fixes: RTKLIB .pos, NMEA, u-blox .ubx, Xsens, or pfnav's along-track "
            "CSV (t, d [, d_std])"
        ),
    ],
    out: Annotated[Path, typer.Option(help="output folder")],
    truth: Annotated[
        Path | None,
        typer.Option(
            help="reference to score against: fixes in any --gnss-format (an RTK track), or "
            "pfnav's truth CSV (t, d [, v, a, b, S])"
        ),
    ] = None,
    particles: Annotated[
        int | None, typer.Option(help="number of particles N (pf, rbpf; 3-D: navigators)")
    ] = None,
    outage: Annotated[
        list[str] | None,
        typer.Option(
            help="START:LENGTH [s] from the first fix; repeatable. START:LENGTH:K keeps the "
            "K highest satellites inside (raw measurements; K = 0: none)"
        ),
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option(
            help="seed of the particle filters (pf, rbpf) and of --gnss-degrade's noise; "
            "with ekf/ukf only together with --gnss-degrade"
        ),
    ] = None,
    proposal: Annotated[str | None, typer.Option(help="the pf's proposal: optimal | prior")] = None,
    filter_: Annotated[
        str | None,
        typer.Option(
            "--filter",
            help="pf | rbpf | ekf | ukf; with --model strapdown, ekf | rbpf, where rbpf is a "
            "bank of closed-loop EKFs resampled on their likelihoods (a Gaussian-sum "
            "particle filter, not Rao-Blackwellised)",
        ),
    ] = None,
    scenario: Annotated[
        str | None, typer.Option(help="apply a simulation scenario's model and filter settings")
    ] = None,
    config: Annotated[Path | None, typer.Option(help="TOML configuration")] = None,
    figures: Annotated[
        bool, typer.Option(help="draw the figures (the paper's four for the 1-D model)")
    ] = True,
    imu_format: Annotated[
        str | None,
        typer.Option(help="auto | pfnav-csv | csv-timetag | generic-csv | xsens | ubx-esf"),
    ] = None,
    gnss_format: Annotated[
        str | None,
        typer.Option(
            help="auto | pfnav-csv | rtklib | nmea | ubx | xsens | ubx-raw | rinex-obs "
            "(the last two: single-point fixes from raw measurements)"
        ),
    ] = None,
    nav: Annotated[
        str | None,
        typer.Option(
            help="RINEX navigation file, or a u-blox log with RXM-SFRBX, for raw measurements "
            "([gnss] nav)"
        ),
    ] = None,
    gnss_degrade: Annotated[
        str | None,
        typer.Option(
            help="SIGMA[:TAU]: feed a seeded noisier copy of the fixes: SIGMA m per horizontal "
            "axis (1.5x vertically), white or Gauss-Markov over TAU s; 3-D: their velocities "
            "get 0.05*SIGMA m/s. Scored against the untouched --truth"
        ),
    ] = None,
    from_s: Annotated[
        float | None,
        typer.Option(
            "--from",
            help="cut the logs: start this many s after the first IMU sample (as in pfnav "
            "allan; --outage counts from the first fix)",
        ),
    ] = None,
    to_s: Annotated[
        float | None,
        typer.Option("--to", help="cut the logs: end this many s after the first IMU sample"),
    ] = None,
    model: Annotated[
        str,
        typer.Option(
            help="auto (a 6-axis IMU log runs strapdown, a one-axis log along-track) | "
            "along-track (the paper's 1-D model) | strapdown (3-D INS)"
        ),
    ] = "auto",
    smooth: Annotated[
        bool,
        typer.Option(
            help="also the smoothed solution (each instant given all the data): "
            "solution_smoothed.*, a track layer, summary 'smoothed'"
        ),
    ] = False,
    coupling: Annotated[
        str,
        typer.Option(
            help="loose (the receiver's fixes) | tight (each satellite's pseudorange and "
            "Doppler: raw measurements, --gnss-format ubx-raw or rinex-obs). 3-D model"
        ),
    ] = "loose",
    truth_offset: Annotated[
        str | None,
        typer.Option(
            help="estimate: score against the truth less its constant offset from the "
            "fixes fed, outside the windows (a truth on another datum, e.g. an RTK track "
            "against raw-measurement fixes; summary truth_offset). 3-D model"
        ),
    ] = None,
    report: Annotated[
        bool,
        typer.Option(
            help="also write report.html: one self-contained page (works offline) with the "
            "settings, the summary, the track, the errors and the sensor estimates"
        ),
    ] = False,
    quiet: Annotated[
        bool, typer.Option(help="no progress bar (none is drawn off a terminal either)")
    ] = False,
    live_start: Annotated[
        float | None,
        typer.Option(
            help="T [s]: decide the start (clock, mount, noise, platform) from the log's "
            "first T s and filter causally, as 'pfnav live' does: its solution is a live "
            "stream's of these files (3-D, loose)"
        ),
    ] = None,
) -> None:
    """Fuse an IMU log with GNSS fixes: in 3-D for a 6-axis log, along the track (the paper's
    model) for a one-axis log or with --model along-track; write the solution, the summary,
    the track, the figures and, with --report, report.html."""
    from pfnav.pipeline.run import run as run_pipeline
    from pfnav.pipeline.types import GnssDegrade, RunRequest

    try:
        if model not in ("auto", "along-track", "strapdown"):
            raise InputError(f"--model {model!r}: auto, along-track or strapdown")
        if particles is not None and particles < 1:
            raise InputError(f"--particles {particles}: the particle count must be at least 1")
        overrides = {
            "filter.particles": particles,
            "filter.seed": seed,
            "imu.format": imu_format,
            "gnss.format": gnss_format,
            "gnss.nav": nav,
            "filter.proposal": proposal,
        }
        only_1d = tuple(
            name
            for name, v in (("--proposal", proposal), ("--scenario", scenario))
            if v is not None
        )
        if model == "strapdown" and only_1d:
            raise InputError(
                f"{only_1d[0]} sets the along-track particle filter; the strapdown model has "
                "no such setting"
            )
        cfg = _load(config, overrides, scenario)
        req = RunRequest(
            imu,
            gnss,
            truth,
            model,
            filter_,
            [Outage.parse(o) for o in (outage or [])],
            (from_s, to_s),
            GnssDegrade.parse(gnss_degrade, cfg.filter.seed),
            smooth,
            only_1d,
            tuple(
                name
                for name, v in (
                    ("--particles", particles),
                    ("--seed", seed),
                    ("--proposal", proposal),
                )
                if v is not None
            ),
        )
        if truth_offset not in (None, "estimate"):
            raise InputError(f"--truth-offset {truth_offset!r}: only 'estimate'")
        req.truth_offset = truth_offset
        if coupling not in ("loose", "tight"):
            raise InputError(f"--coupling {coupling!r}: loose or tight")
        req.coupling = coupling
        req.live_start = live_start
        with progress.showing(not quiet):
            draw = None
            if figures:
                from pfnav.report.figures import draw_run as draw  # matplotlib: 0.4 s
            sol = run_pipeline(cfg, req, out, draw, report)
    except (InputError, ConfigError, ValueError, FilterDegeneracyError) as e:
        _fail(str(e))
    console.print(_summary_table(sol.summary))
    written = "solution.csv, summary.json"
    if sol.track is not None:
        written += ", solution.pos, track.geojson"
    say(f"wrote {out}/{written}" + (", figures/" if figures else ""))
    if report:
        _report_written(out / "report.html")


@app.command()
def live(
    imu: Annotated[
        str,
        typer.Option(
            help="the IMU: tcp://HOST:PORT (pfnav connects), serial://DEVICE?baud=N (lines "
            "of pfnav's generic CSV, [imu] units), or a log file replayed (any --imu-format)"
        ),
    ],
    gnss: Annotated[
        str,
        typer.Option(
            help="the receiver: tcp://HOST:PORT or serial://DEVICE?baud=N (u-blox UBX, "
            "NAV-PVT), or a fixes file replayed (any --gnss-format of fixes)"
        ),
    ],
    out: Annotated[Path, typer.Option(help="output folder, written when the streams end")],
    config: Annotated[Path | None, typer.Option(help="TOML configuration")] = None,
    filter_: Annotated[
        str | None, typer.Option("--filter", help="ekf (default) | rbpf (a bank of EKFs)")
    ] = None,
    particles: Annotated[int | None, typer.Option(help="rbpf: navigators N")] = None,
    seed: Annotated[int | None, typer.Option(help="rbpf: the seed")] = None,
    outage: Annotated[
        list[str] | None, typer.Option(help="START:LENGTH [s] from the first fix; repeatable")
    ] = None,
    truth: Annotated[
        Path | None, typer.Option(help="a reference to score against when the run ends")
    ] = None,
    speed: Annotated[
        float,
        typer.Option(help="a replayed file's pace: 1 its own (real time), 0 as fast as read"),
    ] = 0.0,
    nmea_out: Annotated[
        str | None,
        typer.Option(
            help="tcp://HOST:PORT: pfnav listens and sends GGA, RMC and GST (the filter's σ) "
            "to every client"
        ),
    ] = None,
    json_lines: Annotated[
        bool, typer.Option("--json", help="each output as a JSON line on stdout")
    ] = False,
    start_window: Annotated[
        float,
        typer.Option(help="the IMU seconds the start (clock, mount, noise) is decided from"),
    ] = 60.0,
    sync: Annotated[
        bool,
        typer.Option(
            help="filter an IMU sample only once the GNSS stream has passed its time: the "
            "solution of 'run --live-start' whatever order the streams arrive in (latency "
            "up to a fix interval)"
        ),
    ] = False,
    reconnect_s: Annotated[
        float, typer.Option(help="how long a dropped stream is reconnected to [s]")
    ] = 10.0,
    imu_format: Annotated[str | None, typer.Option(help="a replayed IMU file's format")] = None,
    gnss_format: Annotated[str | None, typer.Option(help="a replayed fixes file's format")] = None,
    figures: Annotated[bool, typer.Option(help="draw the figures when the run ends")] = True,
    report: Annotated[bool, typer.Option(help="also write report.html when the run ends")] = False,
) -> None:
    """Fuse a live receiver and IMU as their samples arrive (3-D, loosely coupled): NMEA and
    JSON lines while it runs, the run's files when the streams end or on Ctrl-C."""
    from pfnav.io.outdir import plan_output
    from pfnav.live.session import LiveOptions, run_live
    from pfnav.pipeline.types import RunRequest
    from pfnav.pipeline.write import run_outputs, write_solution

    err = Console(stderr=True, markup=False)
    try:
        if filter_ not in (None, "ekf", "rbpf"):
            raise InputError(f"--filter {filter_!r}: pfnav live runs ekf or rbpf")
        if particles is not None and filter_ != "rbpf":
            raise InputError("--particles sets the bank's navigators: with --filter rbpf")
        if not (speed >= 0 and speed < float("inf")):
            raise InputError(f"--speed {speed:g}: 0 (as fast as read) or a pace > 0")
        overrides = {
            "filter.particles": particles,
            "filter.seed": seed,
            "imu.format": imu_format,
            "gnss.format": gnss_format,
        }
        cfg = _load(config, overrides)
        opts = LiveOptions(imu, gnss, speed, nmea_out, json_lines, start_window, sync,
                           reconnect_s)  # fmt: skip
        outages = [Outage.parse(o) for o in (outage or [])]
        req = RunRequest(Path(imu), Path(gnss), truth, "strapdown", filter_, outages,
                         live_start=start_window)  # fmt: skip
        inputs = [p for p in (imu, gnss) if "://" not in p] + [truth]
        od = plan_output(out, "live", run_outputs(False, figures, report), inputs,
                         family=run_outputs())  # fmt: skip
        emit = (lambda line: print(line, flush=True)) if json_lines else None
        sol = run_live(cfg, req, opts, emit)
        write_solution(sol, od)
        if figures:
            from pfnav.report.figures import draw_run

            with od.staging("figures") as tmp:
                draw_run(od.root, tmp)
        od.remove_stale()
        if report:
            from pfnav.report.html import write_report

            write_report(od)
    except (InputError, ConfigError, ValueError, FilterDegeneracyError) as e:
        _fail(str(e))
    err.print(_summary_table(sol.summary))
    lat = sol.summary["live"]["latency_ms"]
    if lat.get("outputs"):
        err.print(
            f"latency: median {lat['median']:.2f} ms, 99th percentile {lat['p99']:.2f} ms "
            f"over {lat['outputs']} outputs; the filter runs "
            f"{sol.summary['live']['real_time_margin']:.0f}x real time"
        )
    err.print(f"wrote {out}/solution.csv, summary.json" + (", figures/" if figures else ""))


def _write_report(run_dir: Path) -> None:
    from pfnav.report.html import write_report

    try:
        path = write_report(run_dir)
    except InputError as e:
        _fail(str(e))
    _report_written(path)


def _report_written(path: Path) -> None:
    say(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB, opens offline)")


@app.command("report")
def report_cmd(
    run_dir: Annotated[Path, typer.Argument(help="the --out folder of a finished pfnav run")],
) -> None:
    """Write RUN_DIR/report.html for a finished run: one self-contained page (no network) with
    its settings and inputs, what was skipped, the summary, the track with the fixes and the
    outages, each outage's error with the filter's own bound, and the sensor-error estimates."""
    _write_report(run_dir)


@app.command()
def demo(
    out: Annotated[Path, typer.Option(help="output folder")] = Path("out/demo"),
) -> None:
    """Simulate seed 1, fuse with N = 100 and a 20 s outage at 60 s, print a summary and
    write its report.html."""
    from pfnav.io.outdir import plan_output
    from pfnav.pipeline.run import run as run_pipeline
    from pfnav.pipeline.types import RunRequest
    from pfnav.pipeline.write import run_outputs
    from pfnav.report.figures import draw_run
    from pfnav.sim import DRIVE_1D_FILES, SIMULATE_FAMILY
    from pfnav.sim.drive1d import simulate as simulate_drive

    cfg = PfnavConfig()
    # both folders checked before any work: the run's, and data/ for the simulated logs
    od = plan_output(out, "demo", run_outputs(smooth=False), family=run_outputs())
    data = plan_output(out / "data", "demo", DRIVE_1D_FILES, family=SIMULATE_FAMILY)
    write_simulation(simulate_drive(cfg.simulation, seed=1), data)
    data.remove_stale()
    d = data.root
    req = RunRequest(d / "imu.csv", d / "gnss.csv", d / "truth.csv", outages=[Outage(60.0, 20.0)])
    sol = run_pipeline(cfg, req, od, draw_run, report=True)
    console.print(_summary_table(sol.summary))
    say(f"figures in {out}/figures/, solution in {out}/solution.csv")
    _report_written(out / "report.html")


@app.command()
def compare(
    out: Annotated[Path, typer.Option(help="output folder")],
    runs: Annotated[int, typer.Option(help="seeded simulations R")] = 20,
    scenario: Annotated[
        str, typer.Option(help="a scenario name (see pfnav.montecarlo.scenarios)")
    ] = ("paper"),
    particles: Annotated[
        list[int] | None, typer.Option(help="PF particle counts; repeatable")
    ] = None,
    rbpf_particles: Annotated[
        list[int] | None, typer.Option(help="RBPF particle counts; repeatable")
    ] = None,
    outage: Annotated[
        str | None, typer.Option(help="START:LENGTH [s]; default: the scenario's")
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option(help="tcp://HOST:PORT of a running Dask scheduler")
    ] = None,
    workers: Annotated[int | None, typer.Option(help="local cluster: worker processes")] = None,
    resume: Annotated[
        bool, typer.Option(help="reuse this study's finished runs in OUT/results")
    ] = False,
    replace: Annotated[
        bool,
        typer.Option(help="delete the runs in OUT/results that are not reused (another study's)"),
    ] = False,
    serial: Annotated[bool, typer.Option(help="run in this process, no Dask")] = False,
    smooth: Annotated[
        bool, typer.Option(help="each filter's smoother too, beside the smoothing PCRLB")
    ] = False,
    quiet: Annotated[
        bool, typer.Option(help="no progress bar (none is drawn off a terminal either)")
    ] = False,
) -> None:
    """Every filter on R seeded simulations of a scenario, beside the PCRLB, on Dask."""
    from pfnav.io.outdir import plan_output
    from pfnav.montecarlo import study
    from pfnav.montecarlo.scenarios import get_scenario

    try:
        sc = get_scenario(scenario)
    except ValueError as e:
        raise InputError(f"--scenario: {e}") from None
    if runs < 1:
        raise InputError(f"--runs {runs}: at least one run")
    if any(n < 1 for n in (particles or []) + (rbpf_particles or [])):
        raise InputError("particle counts must be at least 1")
    o = Outage.parse(outage) if outage else sc.outage
    od = plan_output(out, "compare", study.STUDY_OUTPUTS)
    pf_n, rbpf_n = particles or [100, 1000], rbpf_particles or [50]
    jobs = study.plan_jobs(scenario, runs, pf_n, rbpf_n, (o.start_s, o.length_s), smooth)
    res_dir = out / "results"
    # every check on the folder before any work, and nothing deleted without --replace
    try:
        plan = study.plan_results(res_dir, jobs, resume, replace)
    except study.StudyClash as e:
        raise InputError(str(e)) from None
    study.apply_plan(plan)
    identity = study.study_identity(scenario, runs, pf_n, rbpf_n, smooth, jobs)
    study.write_study_json(od, identity)
    if resume:
        say(f"reused {len(plan.reuse)} of {len(jobs)} runs from {res_dir}")
    if plan.delete:
        say(f"deleted {len(plan.delete)} earlier runs from {res_dir} (--replace)")
    with progress.showing(not quiet):
        info = _run_jobs(study, plan.todo, res_dir, serial, scheduler, workers)
    say(f"{info['ran']} filter runs in {info['wall_s']:.1f} s")
    _, md = study.write_study_outputs(out, scenario, runs, o, smooth=smooth, jobs=jobs, outdir=od)
    sys.stdout.write(md)
    say(f"wrote {out}/compare.csv, compare.md, bound.csv, study.json, figures/, results/")


def _run_jobs(study, todo, res_dir: Path, serial, scheduler, workers) -> dict:
    """The study's jobs still to run (``todo``), in this process (``serial``) or on Dask;
    timing and counts. Neither path deletes a result: ``compare`` has sorted the folder."""
    if serial:
        return study.run_serial(todo, res_dir)
    try:
        return study.run_study(todo, res_dir, scheduler, workers, progress=True)
    except OSError as e:
        _fail(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({e})")


@app.command("batch")
def batch_cmd(
    manifest: Annotated[
        Path,
        typer.Argument(help="the fleet's logs: CSV (name,imu,gnss,truth,config,outage) or TOML"),
    ],
    out: Annotated[Path, typer.Option(help="output folder: logs/<name>/ and batch.csv, .md")],
    workers: Annotated[
        int | None, typer.Option(help="local Dask cluster: worker processes")
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option(help="tcp://HOST:PORT of a running Dask scheduler")
    ] = None,
    filter_: Annotated[
        str | None,
        typer.Option("--filter", help="every log's filter (default: each log's, as pfnav run)"),
    ] = None,
    particles: Annotated[int | None, typer.Option(help="every log's particle count")] = None,
    report: Annotated[bool, typer.Option(help="each log's report.html")] = False,
    figures: Annotated[bool, typer.Option(help="each log's figures")] = False,
    quiet: Annotated[bool, typer.Option(help="no progress line per log")] = False,
) -> None:
    """Every log of a manifest through pfnav run's pipeline on Dask (a log whose inputs and
    settings have not changed since its folder was written is not run again); one table for
    the fleet (batch.csv, batch.md, batch.json)."""
    from pfnav.fleet.batch import BATCH_OUTPUTS, BatchSettings, distribution, markdown, run_batch
    from pfnav.fleet.manifest import read_manifest
    from pfnav.io.outdir import plan_output
    from pfnav.io.tables import write_json

    try:
        if workers is not None and workers < 1:
            raise InputError(f"--workers {workers}: at least one")
        if particles is not None and particles < 1:
            raise InputError(f"--particles {particles}: at least 1")
        logs = read_manifest(manifest)
        inputs = [manifest] + [p for lg in logs for p in (lg.imu, lg.gnss, lg.truth, lg.config)]
        od = plan_output(out, "batch", BATCH_OUTPUTS, inputs=inputs)
        settings = BatchSettings(filter_, particles, report, figures)

        def tell(i: int, n: int) -> None:
            if not quiet:
                say(f"{i}/{n} logs run")

        try:
            rows, counts = run_batch(
                logs, out, settings, workers, scheduler, tell, cwd=manifest.resolve().parent
            )
        except OSError as e:
            where = f"--scheduler {scheduler}: cannot reach the Dask scheduler"
            if scheduler is None:
                where = "the local Dask cluster could not be started"
            raise InputError(f"{where} ({e})") from None
    except InputError as e:
        _fail(str(e))
    dist = distribution(rows)
    cols = list(rows[0])
    csv_text = [",".join(cols)]
    for r in rows:
        csv_text.append(",".join(_csv_cell(r[c]) for c in cols))
    od.write_text("batch.csv", "\n".join(csv_text) + "\n")
    md = markdown(rows, dist, counts)
    od.write_text("batch.md", md)
    od.write_with("batch.json", lambda p: write_json(p, {"counts": counts, "logs": rows,
                                                         "distribution": dist}))  # fmt: skip
    sys.stdout.write(md)
    say(f"wrote {out}/batch.csv, batch.md, batch.json, logs/")
    if counts["failed"]:
        raise typer.Exit(1)


def _csv_cell(v) -> str:
    """A CSV field: numbers as the shortest text that reads back, text quoted if it must be."""
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    text = str(v)
    if any(c in text for c in ',"\n'):
        return '"' + text.replace('"', '""') + '"'
    return text


@app.command("allan")
def allan_cmd(
    imu: Annotated[Path, typer.Option(help="IMU log, any --imu-format, recorded at rest")],
    out: Annotated[Path, typer.Option(help="output folder")],
    config: Annotated[Path | None, typer.Option(help="TOML configuration ([imu])")] = None,
    imu_format: Annotated[
        str | None, typer.Option(help="auto | csv-timetag | generic-csv | xsens | ubx-esf")
    ] = None,
    from_s: Annotated[
        float | None,
        typer.Option("--from", help="start this many s after the first IMU sample (as in run)"),
    ] = None,
    to_s: Annotated[
        float | None,
        typer.Option("--to", help="end this many s after the first IMU sample (as in run)"),
    ] = None,
    min_standstill: Annotated[
        float, typer.Option(help="the least standstill to fit [s] (without --from/--to)")
    ] = 10.0,
) -> None:
    """Allan deviation of each accelerometer and gyro axis at rest (the longest standstill,
    or --from/--to), its white noise, bias instability and rate random walk, a figure and an
    [allan] table: the sensor's noise at rest, a floor under the moving level a run
    estimates from the log (with --config, that file merged with it as config.toml)."""
    import json
    import math
    import tomllib

    import numpy as np

    from pfnav.io.imu_logs import read_imu_log
    from pfnav.io.outdir import plan_output
    from pfnav.io.validate import validate_imu
    from pfnav.nav.frames import static_mask
    from pfnav.report.figures import allan_figure
    from pfnav.sensors.allan import allan_deviation, config_snippet, fit_allan, longest_standstill

    cfg = _load(config, {"imu.format": imu_format})
    files = ("allan.json", "allan.toml", "figures/allan.png") + (("config.toml",) if config else ())
    od = plan_output(out, "allan", files, (imu, config))
    samples, _ = read_imu_log(imu, cfg.imu)
    samples = validate_imu(samples, cfg.imu.max_gap_s)
    t, f, w = samples.t, samples.f_m_s2, samples.w_rad_s
    if from_s is not None or to_s is not None:
        rel = t - t[0]
        sel = (rel >= (from_s or 0.0)) & (rel <= (to_s if to_s is not None else np.inf))
        lo, hi = (
            (int(np.argmax(sel)), int(sel.size - np.argmax(sel[::-1]))) if sel.any() else (0, 0)
        )
        how = "the span given (--from/--to)"
    else:
        c = cfg.strapdown
        static = static_mask(
            t, f, w, c.static_window_s, c.static_acc_std, math.radians(c.static_gyro_std_dps)
        )
        lo, hi = longest_standstill(static)
        span = float(t[hi - 1] - t[lo]) if hi > lo else 0.0
        if span < min_standstill:
            _fail(
                f"{imu}: no standstill of {min_standstill:g} s or more (the longest is "
                f"{span:.1f} s): record the sensor at rest, or give --from/--to"
            )
        how = "the longest standstill the IMU shows"
    if hi - lo < 100:
        _fail(f"{imu}: {hi - lo} samples in the span: too few for an Allan deviation")
    seg_t = t[lo:hi]
    rate = 1.0 / float(np.median(np.diff(seg_t)))
    duration = float(seg_t[-1] - seg_t[0])
    sensors = {"accelerometer": f[lo:hi]} | ({"gyro": w[lo:hi]} if w is not None else {})
    fits = {}
    for name, x in sensors.items():
        fits[name] = [fit_allan(*allan_deviation(x[:, j], rate), duration) for j in range(3)]
    units = {"accelerometer": ("m/s^2/sqrt(Hz)", "m/s^2", "m/s^3/sqrt(Hz)"),
             "gyro": ("rad/s/sqrt(Hz)", "rad/s", "rad/s^2/sqrt(Hz)")}  # fmt: skip
    report = {
        "imu": str(imu),
        "segment": {
            "from_s": float(seg_t[0] - t[0]),
            "to_s": float(seg_t[-1] - t[0]),
            "duration_s": duration,
            "rate_hz": rate,
            "how": how,
        },  # fmt: skip
        "sensors": {
            name: [
                {
                    "axis": "xyz"[j],
                    "white_noise": fit.white,
                    "bias_instability": fit.bias_instability,
                    "rate_random_walk": fit.rate_random_walk,
                    "units": units[name],
                    "resolved": fit.resolved,
                }
                for j, fit in enumerate(per)
            ]
            for name, per in fits.items()
        },
    }
    od.write_text("allan.json", json.dumps(report, indent=2) + "\n")
    what = f"{Path(imu).name}, {duration:.0f} s at {rate:.0f} Hz, {how}"
    snippet = config_snippet(fits["accelerometer"], fits.get("gyro"), what)
    od.write_text("allan.toml", snippet)
    if config is not None:
        # the input's own settings (those it sets stay set) with the floors: a copy, never
        # the input itself
        floors = tomllib.loads(snippet)["allan"]
        merged = cfg.model_copy(update={"allan": cfg.allan.model_copy(update=floors)})
        od.write_text("config.toml", dump_config(merged, only_set=True))
    title = f"{Path(imu).name}: {duration:.0f} s at rest ({how}), {rate:.0f} Hz"
    od.write_with("figures/allan.png", lambda p: allan_figure(fits, p, title))
    tab = RichTable(title=f"Allan deviation, {duration:.0f} s at rest ({how})")
    for col in ("sensor", "axis", "white noise", "bias instability", "rate random walk"):
        tab.add_column(col, justify="right" if col not in ("sensor", "axis") else "left")
    for name, per in fits.items():
        k, u = (math.degrees(1.0), "deg/s") if name == "gyro" else (1.0, "m/s^2")
        for j, fit in enumerate(per):
            r = fit.resolved

            def cell(v, ok, unit, k=k):
                return f"{k * v:.3g} {unit}" if ok else "not resolved"

            tab.add_row(
                name, "xyz"[j], cell(fit.white, r["white"], f"{u}/sqrt(Hz)"),
                cell(fit.bias_instability, r["bias_instability"], u),
                cell(fit.rate_random_walk, r["rate_random_walk"], f"{u}/s/sqrt(Hz)"),
            )  # fmt: skip
    console.print(tab)
    sys.stdout.write(snippet)
    extra = ", config.toml (the --config file with these floors)" if config else ""
    say(f"wrote {out}/allan.json, allan.toml, figures/allan.png{extra}")


@app.command("config")
def config_cmd(
    file: Annotated[Path | None, typer.Argument(help="a TOML file to validate")] = None,
    full: Annotated[
        bool, typer.Option("--full", help="with FILE: print the whole configuration it gives")
    ] = False,
) -> None:
    """Print the default configuration; given a file, validate it: "valid" and what it sets
    (``--full``: the whole configuration it gives, every default beside)."""
    try:
        cfg = load_config(file) if file is not None else PfnavConfig()
    except ConfigError as e:
        _fail(str(e))
    if file is None or full:
        sys.stdout.write(dump_config(cfg))
        return
    import tomllib

    data = tomllib.loads(file.read_text())
    keys = [f"[{sec}] {k}" for sec, v in data.items() if isinstance(v, dict) for k in v]
    print(f"{file}: valid; it sets {len(keys)} key(s)" + (": " + ", ".join(keys) if keys else "")
          + " (the rest are the defaults: pfnav config FILE --full prints them all)")  # fmt: skip


def main() -> None:
    """Entry point of the ``pfnav`` command."""
    app()


if __name__ == "__main__":
    main()
