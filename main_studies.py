"""The studies: horizon, Hessians, MPC horizon, parameter sets and robustness.

Each study prints its table, writes its result file (results/studies/<name>.npz)
and its figure (images/Studies/<name>.png; the robustness study also one
figure per scenario), all under a sub-folder named after the settings when
they differ from the defaults. --quick runs reduced grids (for the tests).
See studies.py for what each study computes.

    python main_studies.py [--only horizon,hessians,mpc_horizon,parameter_sets,robustness] [--quick]
"""

import sys
import time

import cli
import config
import console
import pipeline
import plotting
import results_io
import studies
import tracking
from errors import InputError, NumericalError

NAMES = ("horizon", "hessians", "mpc_horizon", "parameter_sets", "robustness")
FLAGS = cli.COMMON + cli.NOMINAL


def parse(argv):
    parser = cli.build_parser(__doc__, FLAGS)
    parser.add_argument("--only", default=",".join(NAMES), help="studies to run, separated by commas")
    parser.add_argument("--quick", action="store_true", help="reduced grids (a few seconds in all)")
    return parser.parse_args(argv)


def _names(text):
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in NAMES]
    if bad or not names:
        raise InputError(f"--only must name studies of {', '.join(NAMES)}, got {text!r}")
    return names


def run(cfg, out, names=NAMES, quick=False, log=print):
    """Run the studies ``names``; save, print and draw each. Returns ``([Study], files)``."""
    pick = 1 if quick else 0
    grids = {k: v[pick] for k, v in studies.GRIDS.items()}
    results_folder = cfg.folder(out.results, "all", "studies")
    figures = plotting.Writer(cfg.folder(out.out, "all", "Studies"), out.formats, out.dpi)
    done, files = [], []
    jobs = out.jobs
    with console.Progress("studies", len(names)) as bar:
        for name in names:
            if name == "horizon":
                study = studies.horizon(cfg, grids["horizon"])
                u_max = tracking.mpc_bounds(cfg, cfg.params)[1]
                figures(plotting.horizon_study(study, config.T_DEFAULT, u_max), "horizon")
            elif name == "hessians":
                study = studies.hessians(cfg)
                figures(plotting.hessian_study(study, cfg.newton.tol), "hessians")
            elif name == "mpc_horizon":
                study = studies.mpc_horizon(cfg, out.results, grids["mpc_horizon"], jobs)
                figures(plotting.mpc_horizon_study(study, cfg.tracking.settle_tol), "mpc_horizon")
            elif name == "parameter_sets":
                study = studies.parameter_sets(cfg, out.results, grids["sets"])
                figures(plotting.parameter_set_study(study, cfg.tracking.settle_tol), "parameter_sets")
            else:
                study, summaries, scenarios, nominal = studies.robustness(cfg, out.results, grids["trials"], jobs)
                s = cfg.tracking
                fig = plotting.trial_error_norms(nominal.t, [sm._replace(name=f"{label}, {sm.name}")
                                                             for label, sm in summaries],
                                                 f"{grids['trials']} seeded perturbations per controller",
                                                 s.settle_tol, s.settle_window)
                figures(fig, "robustness")
                for scenario, label, runs in scenarios:
                    fig = plotting.scenario_figure(nominal.t, [(n, st, c, nominal.x) for n, st, c, _ in runs],
                                                   f"Scenario from x_opt(0): {label}")
                    figures(fig, f"scenario_{scenario}")
            bar.update()
            path = results_io.save(results_folder / f"{study.name}.npz", "study", cfg.to_dict(),
                                   dict(study.arrays, status="ok" if study.ok else "failed",
                                        wall_time_s=study.time_s, table=study.table()))
            files.append(path)
            done.append(study)
            log(f"\n{study.title} ({study.time_s:.1f} s)")
            log(study.table())
    return done, files + figures.paths


def main(argv=None):
    args = parse(argv)
    names = _names(args.only)
    cfg = cli.configuration(args, FLAGS)
    out = cli.outputs(args)
    plotting.setup(out.show)
    print(cfg.summary("all"))
    t0 = time.perf_counter()
    done, files = run(cfg, out, names, args.quick)
    print(f"\nstudies: {time.perf_counter() - t0:.1f} s")
    plotting.show()
    console.files_written(map(pipeline.relative, files))
    failed = [s.name for s in done if not s.ok]
    if failed:
        raise NumericalError("failed", f"cases of the studies {', '.join(failed)} failed (see their tables)")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run(main))

