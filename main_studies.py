"""The studies: horizon, Hessians, MPC horizon, parameter sets, weights, robustness, region of attraction
and basin.

Each study prints its table, writes its result file (results/studies/<name>.npz)
and its figure (images/Studies/<name>.png; the robustness study also one
figure per scenario), all under a sub-folder named after the settings when
they differ from the defaults. --quick runs reduced grids (for the tests);
--full runs the attraction study with 100 random directions per radius
instead of 20. --mpc and --sqp-iterations choose the MPC of the studies of
Task 4 (the attraction study and the basin run every MPC). See studies.py and
regions.py for what each study computes.

The basin maps (--only basin) run N x N closed loops a controller (--grid N,
default 41) over a plane of perturbations (--plane, default delta,th2: the
report's Task 4 delta and the direction orthogonal to it that moves th2 most);
results/studies/basin.npz is reused when it fits. --executor dask runs the
loops of the basin and the attraction study on a dask.distributed cluster: a
LocalCluster of --jobs workers, or the one at --scheduler (docs/scaling.md).

    python main_studies.py [--only horizon,hessians,mpc_horizon,parameter_sets,weights,robustness,attraction,basin]
                           [--quick] [--full] [--grid N] [--plane delta,th2]
                           [--executor fork|dask] [--scheduler tcp://HOST:PORT]
"""

import sys
import time

from flexlink import cli
from flexlink.app import pipeline, regions, results_io, studies, weight_study
from flexlink.base import executor
from flexlink.base.errors import InputError, NumericalError
from flexlink.present import console, plotting, study_plots, style, weight_plots
from reference_curve import T_DEFAULT

NAMES = ("horizon", "hessians", "mpc_horizon", "parameter_sets", "weights", "robustness", "attraction", "basin")
GRID_MAX = 1001  # cells a side of a basin at most (a 201 x 201 map is already hours on two cores)
FLAGS = cli.COMMON + cli.NOMINAL + cli.MPC_KIND


def parse(argv):
    parser = cli.build_parser(__doc__, FLAGS)
    parser.add_argument("--only", default=",".join(NAMES), help="studies to run, separated by commas")
    parser.add_argument("--quick", action="store_true", help="reduced grids (a few seconds in all)")
    parser.add_argument("--full", action="store_true",
                        help=f"the attraction study with {regions.ATTRACTION_FULL} random directions per radius")
    parser.add_argument("--grid", type=cli.number("--grid", int), default=None, metavar="N",
                        help=f"the basin's cells a side (default {regions.BASIN_GRID}; --quick "
                             f"{studies.GRIDS['basin'][1]})")
    parser.add_argument("--plane", type=_plane, default=regions.BASIN_PLANE, metavar="D1,D2",
                        help=f"the basin's plane: two of {', '.join(regions.DIRECTIONS)} (default "
                             f"{','.join(regions.BASIN_PLANE)}: the report's delta and the direction orthogonal to "
                             "it that moves th2 most)")
    return parser.parse_args(argv)


def _plane(text):
    names = tuple(n.strip() for n in text.split(","))
    try:
        regions.plane(names)
    except InputError as err:
        raise cli.argparse.ArgumentTypeError(str(err).replace("--plane: ", "").replace("--plane ", "")) from None
    return names


def grid(args):
    """The basin's cells a side: ``--grid``, else the default (``--quick``: the reduced one)."""
    if args.grid is None:
        return studies.GRIDS["basin"][1 if args.quick else 0]
    if not 2 <= args.grid <= GRID_MAX:
        raise InputError(f"--grid must be between 2 and {GRID_MAX}, got {args.grid}")
    return args.grid


def trials(quick):
    """The trials of the robustness study."""
    return studies.GRIDS["trials"][1 if quick else 0]


def _names(text):
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in NAMES]
    if bad or not names:
        raise InputError(f"--only must name studies of {', '.join(NAMES)}, got {text!r}")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise InputError(f"--only names {', '.join(twice)} more than once, got {text!r}")
    return names


def _basin(cfg, out, grids, pool, note):
    """The basin study, with a progress line per tenth of its cells (a bar on a terminal)."""
    n, names = grids["basin"]
    saved = cfg.folder(out.results, "all", "studies") / f"{regions.basin_name(n, names)}.npz"
    with console.Progress("basin", len(regions.BASIN_CONTROLLERS) * n * n, milestones=True, unit="cells") as bar:
        return regions.basin(cfg, out.results, n, names, pool, saved, log=note or print, on_cells=bar.update)


def _compute(name, cfg, out, grids, note=None, pool=None):
    """Run the study ``name``: its ``Study`` (for the robustness study, its ``studies.Robustness``); the long
    studies say through ``note`` when each part is done; the basin and the attraction study run their loops
    through ``pool`` (default: a fork pool of ``--jobs``)."""
    if name == "horizon":
        return studies.horizon(cfg, grids["horizon"], out.results)
    if name == "hessians":
        return studies.hessians(cfg)
    if name == "mpc_horizon":
        return studies.mpc_horizon(cfg, out.results, grids["mpc_horizon"], out.jobs)
    if name == "parameter_sets":
        return studies.parameter_sets(cfg, out.results, grids["sets"], out.jobs)
    if name == "weights":
        return weight_study.weights(cfg, out.results, *grids["weights"], jobs=out.jobs)
    if name == "attraction":
        return regions.attraction(cfg, out.results, *grids["attraction"], jobs=out.jobs, note=note, pool=pool)
    if name == "basin":
        return _basin(cfg, out, grids, pool or executor.pool(out.jobs), note)
    return studies.robustness(cfg, out.results, grids["trials"], out.jobs, note=note, pool=pool)


# the order in which the studies are computed (others after them): the long ones first, so that their figures
# are drawn while the short ones compute (the results, tables and files keep the order asked for)
ORDER = ("basin", "attraction", "robustness", "weights", "mpc_horizon", "parameter_sets", "hessians", "horizon")
BACKGROUND = ("hessians", "horizon")  # one process each, and short: computed in a worker meanwhile


def _robustness_figures(r, cfg, trials, figures, part):
    """The robustness study's figure of the trials (``part`` 0) or of scenario ``part - 1``."""
    if part == 0:
        s = cfg.tracking
        labelled = [sm._replace(name=f"{label}, {sm.name}") for label, sm in r.summaries]
        figures(plotting.trial_error_norms(r.nominal.t, labelled, f"{trials} seeded perturbations per controller",
                                           s.settle_tol, s.settle_window), "robustness")
        return
    scenario, label, scenario_runs = r.scenarios[part - 1]
    figures(plotting.scenario_runs_figure(r.nominal, scenario_runs, f"Scenario from x_opt(0): {label}"),
            f"scenario_{scenario}")


def figure_parts(name, outcome):
    """The parts of the study ``name``'s figures that can be drawn at once (``figures``' ``part``)."""
    return range(1 + len(outcome.scenarios)) if name == "robustness" else range(1)


def figures(name, outcome, cfg, folder, formats, dpi, trials, part=0):
    """Draw the figures of the study ``name`` from its outcome (``_compute``) into ``folder`` (for the
    robustness study, one ``part`` of them); returns the paths. A ``plotting.Drawer`` runs it while the next
    study computes."""
    writer = style.Writer(folder, formats, dpi)
    tol = cfg.tracking.settle_tol
    if name == "horizon":
        writer(study_plots.horizon_study(outcome, T_DEFAULT, cfg.torque_bounds()[1]), name)
    elif name == "hessians":
        writer(study_plots.hessian_study(outcome, cfg.newton.tol), name)
    elif name == "mpc_horizon":
        writer(study_plots.mpc_horizon_study(outcome, tol), name)
    elif name == "parameter_sets":
        writer(study_plots.parameter_set_study(outcome, tol), name)
    elif name == "attraction":
        writer(study_plots.attraction_study(outcome, tol, cfg.tracking.settle_window), name)
    elif name == "basin":
        writer(study_plots.basin_study(outcome), outcome.name)
    elif name == "weights":
        writer(weight_plots.weight_study_figure(outcome, tol), name)
    else:
        _robustness_figures(outcome, cfg, trials, writer, part)
    return writer.paths


def _grids(quick, full, basin=None, plane=regions.BASIN_PLANE):
    grids = {k: v[1 if quick else 0] for k, v in studies.GRIDS.items()}
    grids["weights"] = weight_study.GRIDS[1 if quick else 0]
    if full:
        grids["attraction"] = (grids["attraction"][0], regions.ATTRACTION_FULL)
    grids["basin"] = (grids["basin"] if basin is None else basin, tuple(plane))
    return grids


def _save(folder, study, cfg):
    """The study's result file (the basin's with the provenance that its reuse checks)."""
    record, source = study.provenance or (cfg.to_dict(), "")
    return results_io.save(folder / f"{study.name}.npz", "study", record,
                           dict(study.arrays, status="ok" if study.ok else "failed", wall_time_s=study.time_s,
                                table=study.table()), source_fingerprint=source)


def run(cfg, out, names=NAMES, quick=False, log=print, drawer=None, full=False, basin=None,
        plane=regions.BASIN_PLANE, pool=None):
    """Run the studies ``names`` (in ``ORDER``; ``full``: the attraction study's long grid; ``basin``: the
    basin's cells a side, default ``studies.GRIDS``'; ``plane`` its plane); save, print and draw each (through
    ``drawer``, see ``main_task1.run``, while the next study computes), the basin's and the attraction study's
    loops through ``pool`` (default: fork pools of ``--jobs``). Returns ``([Study], files)`` in the order of
    ``names``."""
    own = drawer is None
    drawer = plotting.Drawer.for_outputs(out) if own else drawer
    grids = _grids(quick, full, basin, plane)
    results_folder = cfg.folder(out.results, "all", "studies")
    folder = cfg.folder(out.out, "all", "Studies")
    done = {}
    background = executor.pool(out.jobs)
    later = {name: background.submit(_compute, name, cfg, out, grids) for name in names if name in BACKGROUND}
    order = sorted((n for n in names if n not in later), key=lambda n: ORDER.index(n) if n in ORDER else len(ORDER))
    with console.Progress("studies", len(names), milestones=True) as bar:
        for name in order + list(later):
            part = lambda text, name=name: bar.note(f"  {name}: {text}")  # noqa: E731
            outcome = later[name].result() if name in later else _compute(name, cfg, out, grids, part, pool)
            study = outcome.study if isinstance(outcome, studies.Robustness) else outcome
            if out.plots:
                for part in figure_parts(name, outcome):
                    drawer.submit(figures, name, outcome, cfg, folder, out.formats, out.dpi, grids["trials"], part)
            bar.update(note=f"{name} done ({study.time_s:.1f} s)")
            done[name] = (study, _save(results_folder, study, cfg))
    for name in names:
        study = done[name][0]
        log(f"\n{study.title} ({study.time_s:.1f} s)")
        log(study.table())
    files = [done[name][1] for name in names]
    return [done[name][0] for name in names], files + (drawer.wait() if own else [])


def main(argv=None):
    args = parse(argv)
    names = _names(args.only)
    if args.quick and args.full:
        raise InputError("--quick and --full exclude each other: --quick runs reduced grids, --full the attraction "
                         "study's largest")
    cfg = cli.configuration(args, FLAGS)
    out = cli.outputs(args)
    cli.check_limits(cfg, ("task3", "task4"), trials(args.quick))
    n = grid(args)
    style.setup(out.show, out.plots)
    print(console.config_line(cfg, "all"))
    t0 = time.perf_counter()
    with cli.open_pool(out) as pool:  # a cluster that cannot be reached stops the run here, before any work
        if out.executor == "dask":
            print(f"dask: {pool.workers} workers at {pool.address}")
        done, files = run(cfg, out, names, args.quick, full=args.full, basin=n, plane=args.plane, pool=pool)
    print(f"\nstudies: {time.perf_counter() - t0:.1f} s")
    style.show()
    console.files_written(map(pipeline.relative, files))
    failed = [s.name for s in done if not s.ok]
    if failed:
        raise NumericalError("failed", f"cases of the studies {', '.join(failed)} failed (see their tables)")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
