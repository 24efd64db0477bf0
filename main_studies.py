"""The studies: horizon, Hessians, MPC horizon, parameter sets, weights, robustness and region of attraction.

Each study prints its table, writes its result file (results/studies/<name>.npz)
and its figure (images/Studies/<name>.png; the robustness study also one
figure per scenario), all under a sub-folder named after the settings when
they differ from the defaults. --quick runs reduced grids (for the tests);
--full runs the attraction study with 100 random directions per radius
instead of 20. --mpc and --sqp-iterations choose the MPC of the studies of
Task 4 (the attraction study runs every MPC). See studies.py for what each
study computes.

    python main_studies.py [--only horizon,hessians,mpc_horizon,parameter_sets,weights,robustness,attraction]
                           [--quick] [--full]
"""

import sys
import time

from flexlink import cli
from flexlink.app import pipeline, results_io, studies, weight_study
from flexlink.base import executor
from flexlink.base.errors import InputError, NumericalError
from flexlink.present import console, plotting, study_plots, style, weight_plots
from reference_curve import T_DEFAULT

NAMES = ("horizon", "hessians", "mpc_horizon", "parameter_sets", "weights", "robustness", "attraction")
FLAGS = cli.COMMON + cli.NOMINAL + cli.MPC_KIND


def parse(argv):
    parser = cli.build_parser(__doc__, FLAGS)
    parser.add_argument("--only", default=",".join(NAMES), help="studies to run, separated by commas")
    parser.add_argument("--quick", action="store_true", help="reduced grids (a few seconds in all)")
    parser.add_argument("--full", action="store_true",
                        help=f"the attraction study with {studies.ATTRACTION_FULL} random directions per radius")
    return parser.parse_args(argv)


def trials(quick):
    """The trials of the robustness study."""
    return studies.GRIDS["trials"][1 if quick else 0]


def _names(text):
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in NAMES]
    if bad or not names:
        raise InputError(f"--only must name studies of {', '.join(NAMES)}, got {text!r}")
    return names


def _compute(name, cfg, out, grids, note=None):
    """Run the study ``name``: its ``Study`` (for the robustness study, its ``studies.Robustness``); the long
    studies say through ``note`` when each part is done."""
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
        return studies.attraction(cfg, out.results, *grids["attraction"], jobs=out.jobs, note=note)
    return studies.robustness(cfg, out.results, grids["trials"], out.jobs, note=note)


# the order in which the studies are computed (others after them): the long ones first, so that their figures
# are drawn while the short ones compute (the results, tables and files keep the order asked for)
ORDER = ("attraction", "robustness", "weights", "mpc_horizon", "parameter_sets", "hessians", "horizon")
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
    elif name == "weights":
        writer(weight_plots.weight_study_figure(outcome, tol), name)
    else:
        _robustness_figures(outcome, cfg, trials, writer, part)
    return writer.paths


def _grids(quick, full):
    grids = {k: v[1 if quick else 0] for k, v in studies.GRIDS.items()}
    grids["weights"] = weight_study.GRIDS[1 if quick else 0]
    if full:
        grids["attraction"] = (grids["attraction"][0], studies.ATTRACTION_FULL)
    return grids


def run(cfg, out, names=NAMES, quick=False, log=print, drawer=None, full=False):
    """Run the studies ``names`` (in ``ORDER``; ``full``: the attraction study's long grid); save, print and
    draw each (through ``drawer``, see ``main_task1.run``, while the next study computes). Returns
    ``([Study], files)`` in the order of ``names``."""
    own = drawer is None
    drawer = plotting.Drawer.for_outputs(out) if own else drawer
    grids = _grids(quick, full)
    results_folder = cfg.folder(out.results, "all", "studies")
    folder = cfg.folder(out.out, "all", "Studies")
    done = {}
    background = executor.executor(out.jobs)
    later = {name: background.submit(_compute, name, cfg, out, grids) for name in names if name in BACKGROUND}
    order = sorted((n for n in names if n not in later), key=lambda n: ORDER.index(n) if n in ORDER else len(ORDER))
    with console.Progress("studies", len(names), milestones=True) as bar:
        for name in order + list(later):
            part = lambda text, name=name: bar.note(f"  {name}: {text}")  # noqa: E731
            outcome = later[name].result() if name in later else _compute(name, cfg, out, grids, part)
            study = outcome.study if isinstance(outcome, studies.Robustness) else outcome
            if out.plots:
                for part in figure_parts(name, outcome):
                    drawer.submit(figures, name, outcome, cfg, folder, out.formats, out.dpi, grids["trials"], part)
            bar.update(note=f"{name} done ({study.time_s:.1f} s)")
            path = results_io.save(results_folder / f"{study.name}.npz", "study", cfg.to_dict(),
                                   dict(study.arrays, status="ok" if study.ok else "failed",
                                        wall_time_s=study.time_s, table=study.table()))
            done[name] = (study, path)
    for name in names:
        study = done[name][0]
        log(f"\n{study.title} ({study.time_s:.1f} s)")
        log(study.table())
    files = [done[name][1] for name in names]
    return [done[name][0] for name in names], files + (drawer.wait() if own else [])


def main(argv=None):
    args = parse(argv)
    names = _names(args.only)
    cfg = cli.configuration(args, FLAGS)
    out = cli.outputs(args)
    cli.check_limits(cfg, ("task3", "task4"), trials(args.quick))
    style.setup(out.show, out.plots)
    print(console.config_line(cfg, "all"))
    t0 = time.perf_counter()
    done, files = run(cfg, out, names, args.quick, full=args.full)
    print(f"\nstudies: {time.perf_counter() - t0:.1f} s")
    style.show()
    console.files_written(map(pipeline.relative, files))
    failed = [s.name for s in done if not s.ok]
    if failed:
        raise NumericalError("failed", f"cases of the studies {', '.join(failed)} failed (see their tables)")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))
