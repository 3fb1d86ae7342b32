"""The ``solo-gym`` command line: run one episode, view a recording, compare the MPC variants, sweep a grid.

::

    solo-gym run --controller linear --scenario straight [--duration 11] [--seed 0] [--rrd run.rrd] [--viewer]
                 [--tuned linear@k_feedback=0.16 | --policy PATH]
    solo-gym view run.rrd [--web]
    solo-gym compare --scenario all --variants linear,nonlinear,footsteps --seeds 3 --out runs/cmp [--workers 2]
                     [--backend local|ray] [--address ADDR] [--policy PATH[,PATH...]]
                     [--record push/30N-phase3[,CASE...]]
    solo-gym sweep --variants linear,footsteps --seeds 3 --out runs/sw --param payload=0:3:0.5 [--param ...]
                   [--grid FILE.toml] [--scenario walk|straight|s-turn] [--workers W] [--backend local|ray]
    solo-gym demo
    solo-gym imitate ... | solo-gym train ...   (agents/cli.py, through the solo_gym.commands entry points)

Bad input (unknown names, ``--seeds 0``, an empty ``--out`` or one that cannot be written, an
``--rrd`` that cannot be written, a file that ``view`` cannot show, ...) stops with exit code 2
and a message saying what was expected and what came, before any episode runs. A missing
optional dependency, a missing display for ``--viewer`` or an unavailable variant stops with
exit code 1. MuJoCo's warnings go to the log (``solo_gym.mujoco_log``), not to a
``MUJOCO_LOG.TXT`` in the current directory.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from collections.abc import Sequence

from controllers.mpc import BUILTIN_VARIANTS, variant_names
from solo_gym import interrupts
from solo_gym.cli_args import (
    EXIT_FAILURE,
    EXIT_USAGE,
    CLIError,
    force_list,
    non_negative_int,
    output_dir,
    positive_int,
    positive_seconds,
    recording_file,
)
from solo_gym.episodes import (
    GAIT_PHASES,
    PUSH_FORCES,
    SCENARIO_DESCRIPTIONS,
    SCENARIO_NAMES,
    EpisodeSpec,
    parse_push_case,
    push_case_name,
    scenario_cases,
)
from solo_gym.executors import ExecutorUnavailable, available_cores
from solo_gym.mujoco_log import route_mujoco_warnings
from solo_gym.render import has_display

DEMO_OUT = os.path.join("runs", "demo")
DEMO_SCENARIOS = SCENARIO_NAMES  # all of them, one seed each (the README gives the demo's run time)
DEMO_PUSH_FORCES = (25.0, 30.0, 35.0)  # newtons: around the survival limit of a 0.1 s lateral push
# Entry points of this group add subcommands: ``add(subparsers, CLIError)`` (e.g. agents.cli's
# imitate and train, declared in pyproject.toml), so the command line never imports them by name.
COMMANDS_GROUP = "solo_gym.commands"


def _scenario_help() -> str:
    return "; ".join(f"{name}: {text}" for name, text in SCENARIO_DESCRIPTIONS.items())


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``solo-gym``."""
    parser = argparse.ArgumentParser(
        prog="solo-gym",
        description="Solo-12 in MuJoCo with the MPC + whole-body control stack of Léziart et al. (RA-L 2022).",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command")
    sub.required = True

    run = sub.add_parser("run", help="run one episode and print its metrics")
    run.add_argument("--controller", required=True, help=f"MPC variant: {', '.join(variant_names())}")
    run.add_argument(
        "--tuned",
        metavar="VARIANT@NAME=VALUE[,...]",
        help="run the row of compare's --tuned instead: the variant with changed stack settings "
        "(e.g. linear@k_feedback=0.16; VARIANT is --controller's)",
    )
    run.add_argument(
        "--policy",
        metavar="PATH",
        help="run the row of compare's --policy instead: a footstep policy (policy.zip or its folder) "
        "trained on --controller's variant, setting the residuals",
    )
    run.add_argument("--scenario", required=True, help=f"one of {', '.join(SCENARIO_NAMES)}")
    run.add_argument(
        "--case",
        help="case of a multi-case scenario, with or without its scenario's name (push: e.g. 30N-phase3 or "
        "push/30N-phase3; compensation: on/off; default: its first case)",
    )
    run.add_argument("--duration", type=positive_seconds, help="seconds (default: the scenario's own)")
    run.add_argument("--seed", type=non_negative_int, default=0, help="episode seed (default 0)")
    run.add_argument("--rrd", type=recording_file, metavar="FILE", help="record the episode to a Rerun .rrd file")
    run.add_argument("--viewer", action="store_true", help="stream the episode to a Rerun viewer window")
    run.add_argument("--no-timing", action="store_true", help="skip the wall-clock solve/tick times")
    _sensors_option(run)
    run.set_defaults(handler=_cmd_run, subparser=run)

    view = sub.add_parser("view", help="open a Rerun recording (.rrd)")
    view.add_argument("file", help="the .rrd file")
    view.add_argument(
        "--web", action="store_true", help="serve the web viewer on 127.0.0.1 (no display needed) until Ctrl-C"
    )
    view.set_defaults(handler=_cmd_view, subparser=view)

    compare = sub.add_parser(
        "compare", help="compare MPC variants on identical seeded episodes; writes report.md, plots, results"
    )
    compare.add_argument(
        "--scenario", required=True, help=f"'all' or comma-separated names: {', '.join(SCENARIO_NAMES)}"
    )
    compare.add_argument(
        "--variants", default=",".join(BUILTIN_VARIANTS), help=f"comma-separated: {', '.join(variant_names())}"
    )
    compare.add_argument("--seeds", type=positive_int, default=3, help="seeds per case, 0..N-1 (default 3)")
    compare.add_argument(
        "--out", required=True, type=output_dir, metavar="DIR", help="output directory (a rerun resumes there)"
    )
    compare.add_argument(
        "--workers", type=positive_int, default=1, help="parallel worker processes (default 1; same numbers)"
    )
    compare.add_argument(
        "--duration",
        type=positive_seconds,
        help="seconds per episode of straight, s-turn, outdoor, compensation (default 11; push episodes keep theirs)",
    )
    compare.add_argument(
        "--push-forces",
        type=force_list,
        help=f"push grid in N (default {','.join(f'{f:g}' for f in PUSH_FORCES)})",
    )
    compare.add_argument(
        "--policy",
        metavar="PATH[,PATH...]",
        help="footstep policies (policy.zip or its folder): a row each (e.g. linear+bc_footsteps) on its base variant",
    )
    compare.add_argument(
        "--tuned",
        action="append",
        default=[],
        metavar="VARIANT@NAME=VALUE[,...]",
        help="a variant with changed stack settings as a row of its own, e.g. linear@k_feedback=0.16 "
        "(the Raibert gain of eq. 11, s) or footsteps@latency=0.01 (solve delay, s); repeatable",
    )
    compare.add_argument(
        "--record",
        metavar="CASE[,CASE...]",
        help="after the comparison, re-run these cases (e.g. push/30N-phase3) into DIR/recordings/"
        "SCENARIO/CASE_seedK.rrd: every row side by side in one Rerun recording per seed",
    )
    _sensors_option(compare)
    _backend_options(compare)
    compare.epilog = "Scenarios — " + _scenario_help()
    compare.set_defaults(handler=_cmd_compare, subparser=compare)

    _sweep_parser(sub)

    demo = sub.add_parser(
        "demo",
        help="a short comparison of the available variants: every scenario, 1 seed, a 3-force push grid",
    )
    demo.add_argument(
        "--out", default=DEMO_OUT, type=output_dir, metavar="DIR", help=f"output directory (default {DEMO_OUT})"
    )
    demo.add_argument(
        "--workers", type=positive_int, default=available_cores(), help="worker processes (default: CPU cores)"
    )
    demo.set_defaults(handler=_cmd_demo, subparser=demo)

    _plugged_commands(sub)
    sub.metavar = "{" + ",".join(sub.choices) + "}"
    return parser


def _plugged_commands(sub) -> None:
    """Add the subcommands of the installed ``solo_gym.commands`` entry points (a broken one: a warning)."""
    from importlib.metadata import entry_points

    for entry in sorted(entry_points(group=COMMANDS_GROUP), key=lambda e: e.name):
        try:
            add = entry.load()
            add(sub, CLIError)
        except (ImportError, AttributeError, TypeError, argparse.ArgumentError) as err:
            logging.getLogger(__name__).warning(
                "the %s entry point %r (%s) adds no subcommands: %s: %s",
                COMMANDS_GROUP,
                entry.name,
                entry.value,
                type(err).__name__,
                err,
            )


def _sensors_option(sub: argparse.ArgumentParser) -> None:
    from solo_gym.episodes import SENSOR_MODELS

    sub.add_argument(
        "--sensors",
        choices=SENSOR_MODELS,
        default=SENSOR_MODELS[0],
        help="solo12 (default): Solo-12's sensor noise and an IMU mounting error, drawn from each episode's "
        "seed; ideal: the simulator's sensors exactly",
    )


def _backend_options(sub: argparse.ArgumentParser) -> None:
    from solo_gym.executors import EXECUTORS

    sub.add_argument(
        "--backend",
        choices=EXECUTORS,
        default="local",
        help="local: --workers processes; ray: Ray tasks on a local instance of --workers CPUs or on --address",
    )
    sub.add_argument("--address", metavar="ADDR", help="address of a running Ray cluster (with --backend ray)")


def _sweep_parser(sub) -> None:
    from solo_gym.sweep.grid import MAX_CELLS, PARAMETERS
    from solo_gym.sweep.plan import SWEEP_SCENARIOS

    sweep = sub.add_parser(
        "sweep", help="sweep episode/controller parameters over a grid; maps of survival and tracking, breaking points"
    )
    sweep.add_argument("--variants", default="", help=f"comma-separated: {', '.join(variant_names())}")
    sweep.add_argument(
        "--tuned",
        action="append",
        default=[],
        metavar="VARIANT@NAME=VALUE[,...]",
        help="a row of a variant with changed stack settings, as compare's (e.g. linear@foothold_map=1); repeatable",
    )
    sweep.add_argument("--seeds", type=positive_int, required=True, help="seeds per cell, FIRST..FIRST+N-1")
    sweep.add_argument("--first-seed", type=non_negative_int, default=0, help="the first seed (default 0)")
    sweep.add_argument(
        "--out", required=True, type=output_dir, metavar="DIR", help="output directory (a rerun resumes there)"
    )
    sweep.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=v1,v2,...",
        help="an axis of the grid: a list of values or start:stop:step (inclusive); repeatable",
    )
    sweep.add_argument("--grid", metavar="FILE.toml", help="grids in a TOML file (--param axes are added to each)")
    sweep.add_argument(
        "--scenario", default="walk", choices=SWEEP_SCENARIOS, help="the episode every cell changes (default walk)"
    )
    sweep.add_argument("--duration", type=positive_seconds, help="seconds per episode (default: the scenario's)")
    sweep.add_argument(
        "--workers", type=positive_int, default=1, help="parallel workers (default 1; same numbers; Ray: its CPUs)"
    )
    _sensors_option(sweep)
    _backend_options(sweep)
    sweep.add_argument("--yes", action="store_true", help=f"run a sweep of more than {MAX_CELLS} cells")
    sweep.epilog = "Parameters — " + "; ".join(f"{p.label}: {p.description}" for p in PARAMETERS.values())
    sweep.set_defaults(handler=_cmd_sweep, subparser=sweep)


# --- commands -----------------------------------------------------------------------------
def _check_names(parser: argparse.ArgumentParser, text: str, valid: Sequence[str], what: str, allow_all=False):
    from solo_gym.compare import parse_names

    try:
        return parse_names(text, valid, what, allow_all=allow_all)
    except ValueError as err:
        parser.error(str(err))


def _unavailable(variants: Sequence[str]) -> dict[str, str]:
    from solo_gym.compare import check_variant_available

    problems = {}
    for variant in variants:
        message = check_variant_available(variant)
        if message is not None:
            problems[variant] = message
    return problems


def _cmd_run(args, parser, argv) -> int:
    variant = _check_names(parser, args.controller, variant_names(), "controller")
    if len(variant) != 1:
        parser.error(f"--controller takes one variant, got {args.controller!r}")
    variant = variant[0]
    scenario = _check_names(parser, args.scenario, SCENARIO_NAMES, "scenario")
    if len(scenario) != 1:
        parser.error(f"--scenario takes one scenario, got {args.scenario!r}")
    if args.case is not None:
        args.case = args.case.removeprefix(f"{scenario[0]}/")  # push/30N-phase3 as 30N-phase3
    forces = None
    if scenario[0] == "push" and args.case is not None:
        push = parse_push_case(args.case)
        if push is None:
            parser.error(
                f"a push case is <force>N-phase<0-{GAIT_PHASES - 1}>, e.g. {push_case_name(PUSH_FORCES[0], 3)}; "
                f"got {args.case!r}"
            )
        forces = (push[0],)
    try:
        cases = scenario_cases(scenario[0], args.seed, duration=args.duration, push_forces=forces, sensors=args.sensors)
    except ValueError as err:
        parser.error(str(err))
    names = [c.name for c in cases]
    hint = None
    if args.case is None:
        case = cases[0]
        if len(cases) > 1:
            hint = _other_cases_hint(scenario[0], names)
    elif args.case in names:
        case = cases[names.index(args.case)]
    else:
        parser.error(f"unknown case {args.case!r} of scenario {scenario[0]!r}; valid: {', '.join(names)}")
    spec, label, policy = case.spec, variant, None
    if args.tuned is not None and args.policy is not None:
        parser.error("--tuned and --policy are two kinds of row (VARIANT@... and VARIANT+POLICY); give one")
    if args.tuned is not None:
        from solo_gym.compare import tuned_row
        from solo_gym.compare.plan import tuned_spec

        try:
            row = tuned_row(args.tuned)
        except ValueError as err:
            parser.error(str(err))
        if row.base != variant:
            parser.error(
                f"--tuned {args.tuned!r} tunes {row.base!r}, not --controller {variant!r}; give the same variant"
            )
        spec, label = tuned_spec(spec, row.overrides), row.label
    if args.policy is not None:
        policy_row = _policy_rows(parser, args.policy)
        if len(policy_row) != 1:
            parser.error(f"--policy takes one policy in run, got {args.policy!r}")
        policy_row = policy_row[0]
        if policy_row.base != variant:
            parser.error(
                f"--policy {args.policy!r} was trained on {policy_row.base!r}, not on --controller {variant!r}; "
                f"run it with --controller {policy_row.base}"
            )
        label, policy = policy_row.label, policy_row.path
    problem = _unavailable([variant])
    if problem:
        raise CLIError(problem[variant])

    wrap = None
    if args.rrd is not None or args.viewer:
        from solo_gym import recorder

        if args.rrd is not None:
            try:
                recorder.check_recording_path(args.rrd)
            except ValueError as err:
                parser.error(f"--rrd: {err}")
        if recorder.rr is None:
            raise CLIError(f"recording needs the Rerun extra: {recorder.INSTALL_HINT}")
        if args.viewer and not has_display():
            raise CLIError("--viewer needs a display (DISPLAY/WAYLAND_DISPLAY unset); record with --rrd FILE instead")

        def wrap(env):
            return recorder.RerunRecorder(env, path=args.rrd, spawn=bool(args.viewer))

    from solo_gym.rollout import run_episode

    if hint is not None:
        print(hint, flush=True)
    print(f"{scenario[0]}/{case.name} with {label}, seed {args.seed}, {spec.duration:g} s ...", flush=True)
    try:
        result = run_episode(
            spec, variant, timing=not args.no_timing, wrap=wrap, visual_meshes=wrap is not None, policy=policy
        )
    except (ImportError, RuntimeError) as err:  # the recorder's missing rerun / no display
        raise CLIError(str(err)) from err
    _print_metrics(result.spec, result.metrics, result.timing)
    if args.rrd is not None:
        print(f"recording: {args.rrd}")
    return 0


def _other_cases_hint(scenario: str, names: Sequence[str]) -> str:
    """Return the line saying that a run takes a scenario's first case, and how to pick another."""
    if scenario == "push":
        example = f"{scenario}/{push_case_name(PUSH_FORCES[-1], 3)}"
        pick = f"--case <force>N-phase<0-{GAIT_PHASES - 1}>, e.g. --case {example}"
    else:
        pick = "--case " + "|".join(names)
    return f"{scenario} has {len(names)} cases; running the first, {names[0]} (pick another with {pick})"


def _print_metrics(spec: EpisodeSpec, metrics: dict, timing: dict) -> None:
    width = max(len(k) for k in (*metrics, *timing))
    for name, value in (*metrics.items(), *timing.items()):
        if isinstance(value, float):
            text = f"{value:.4g}"
        else:
            text = str(value)
        print(f"  {name:<{width}}  {text}")


def _cmd_view(args, parser, argv) -> int:
    if not os.path.isfile(args.file):
        parser.error(f"expected an existing .rrd file, got {args.file!r}")
    try:
        from solo_gym.recorder import view
    except ImportError as err:
        raise CLIError(f"viewing needs the Rerun extra: {err}") from err
    try:
        view(args.file, web=args.web)
    except ValueError as err:  # not a recording the viewer could show
        parser.error(str(err))
    except (ImportError, RuntimeError, FileNotFoundError) as err:
        raise CLIError(str(err)) from err
    return 0


def _check_backend(parser, backend: str, workers: int, address: str | None) -> None:
    """Stop before any episode if the backend cannot be used (bad options or an unreachable --address:
    exit 2; Ray missing: exit 1); warn if ``workers`` exceeds this machine's cores."""
    from solo_gym.executors import RayExecutor, make_executor

    try:
        chosen = make_executor(backend, workers, address)
    except ValueError as err:
        parser.error(str(err))
    except ImportError as err:
        raise CLIError(str(err)) from err
    if isinstance(chosen, RayExecutor):
        try:
            chosen.check_address()
        except ConnectionError as err:
            raise CLIError(str(err), EXIT_USAGE) from err
    cores = available_cores()
    if address is None and workers > cores:  # on a cluster, --workers does not start processes here
        print(
            f"warning: --workers {workers} is more than the {cores} CPU core(s) of this machine: the extra "
            "worker processes share those cores (no faster, more memory); at most one process per episode starts",
            file=sys.stderr,
            flush=True,
        )


def _compare(
    parser,
    scenarios,
    variants,
    seeds,
    out,
    workers,
    duration,
    push_forces,
    argv,
    skip_unavailable=False,
    backend="local",
    address=None,
    policies=(),
    sensors="solo12",
    tuned=(),
    record=None,
) -> int:
    from solo_gym.compare import check_output_dir, parse_record_cases, plan_episodes, run_compare

    try:
        planned = plan_episodes(scenarios, variants, seeds, duration, push_forces, policies, sensors, tuned)
        recorded = [] if record is None else parse_record_cases(record, planned)
        check_output_dir(out)
    except ValueError as err:
        parser.error(str(err))
    if recorded:
        from solo_gym import recorder

        if recorder.rr is None:
            raise CLIError(f"--record needs the Rerun extra: {recorder.INSTALL_HINT}")
    _check_backend(parser, backend, workers, address)
    problems = _unavailable(list(dict.fromkeys([*variants, *(row.base for row in (*tuned, *policies))])))
    if problems and skip_unavailable:
        for variant, message in problems.items():
            print(f"skipping {variant}: {message}", file=sys.stderr)
        variants = [v for v in variants if v not in problems]
        if not variants:
            raise CLIError("no MPC variant is available")
        planned = plan_episodes(scenarios, variants, seeds, duration, push_forces, sensors=sensors)
    elif problems:
        others = [v for v in variants if v not in problems]
        hint = f"; compare the others with --variants {','.join(others)}" if others else ""
        raise CLIError("\n".join(problems.values()) + hint)
    n = len({p.key for p in planned})
    rows = [*variants, *(row.label for row in tuned), *(row.label for row in policies)]
    print(f"{n} episodes ({', '.join(scenarios)} x {', '.join(rows)} x {seeds} seed(s)) into {out}", flush=True)
    from solo_gym.compare import command_line, policy_pairing

    for row in policies:
        print(f"{row.label}: {policy_pairing(row, rows)}", flush=True)

    start = time.perf_counter()
    try:
        outcome = run_compare(
            out,
            scenarios,
            variants,
            seeds,
            workers=workers,
            duration=duration,
            push_forces=push_forces,
            command_line=command_line(argv),
            backend=backend,
            address=address,
            policies=policies,
            sensors=sensors,
            tuned=tuned,
        )
    except ConnectionError as err:  # a Ray cluster that cannot be reached: a bad --address
        raise CLIError(str(err), EXIT_USAGE) from err
    except ExecutorUnavailable as err:  # e.g. a local Ray instance that would not stay on loopback
        raise CLIError(str(err)) from err
    code = _summary(outcome, start)
    if recorded:
        code = max(code, _record(out, planned, recorded))
    return code


def _record(out: str, planned, cases) -> int:
    """Re-run the recorded cases into paired recordings; return 1 if a row's metrics differ from the stored ones."""
    from solo_gym.compare import record_cases

    recorded = record_cases(out, planned, cases)
    for path in recorded.recordings:
        print(f"recording: {path} (solo-gym view {path})")
    for name in recorded.unchecked:
        print(f"warning: {name} has no stored result (its episode failed): recorded, not checked", file=sys.stderr)
    if recorded.mismatched:
        print(
            "error: the recorded episodes differ from results.jsonl (not deterministic?): "
            + "; ".join(recorded.mismatched),
            file=sys.stderr,
        )
        return EXIT_FAILURE
    return 0


def _summary(outcome, start: float) -> int:
    """Print what a compare or sweep run did; return its exit code (1 if an episode failed)."""
    print(
        f"{outcome.n_run} episodes run, {outcome.n_skipped} already done, {outcome.n_errors} failed "
        f"({time.perf_counter() - start:.0f} s). Report: {outcome.report}"
    )
    return EXIT_FAILURE if outcome.n_errors else 0


def _cmd_compare(args, parser, argv) -> int:
    scenarios = _check_names(parser, args.scenario, SCENARIO_NAMES, "scenario", allow_all=True)
    variants = _check_names(parser, args.variants, variant_names(), "variant")
    policies = _policy_rows(parser, args.policy)
    from solo_gym.compare import tuned_row

    try:
        tuned = [tuned_row(text) for text in args.tuned]
    except ValueError as err:
        parser.error(str(err))
    return _compare(
        parser,
        scenarios,
        variants,
        args.seeds,
        args.out,
        args.workers,
        args.duration,
        args.push_forces,
        argv,
        backend=args.backend,
        address=args.address,
        policies=policies,
        sensors=args.sensors,
        tuned=tuned,
        record=args.record,
    )


def _policy_rows(parser: argparse.ArgumentParser, text: str | None) -> list:
    """Return the policy rows of ``--policy`` (exit 2, before any episode, if one cannot run)."""
    if text is None:
        return []
    from solo_gym.compare import policy_rows

    paths = [p.strip() for p in text.split(",") if p.strip()]
    if not paths:
        parser.error("--policy: no path given; expected PATH[,PATH...] of policy.zip files or their folders")
    try:
        return policy_rows(paths)
    except ValueError as err:
        parser.error(str(err))


def _cmd_sweep(args, parser, argv) -> int:
    from solo_gym.compare import check_output_dir, command_line, tuned_row
    from solo_gym.sweep import build_grids, plan_sweep, run_sweep

    variants = []
    if args.variants or not args.tuned:
        variants = _check_names(parser, args.variants, variant_names(), "variant")
    try:
        tuned = [tuned_row(text) for text in args.tuned]
        grids = build_grids(args.param, args.grid, confirmed=args.yes)
        planned = plan_sweep(
            grids, variants, args.seeds, args.scenario, args.duration, args.sensors, tuned, args.first_seed
        )
        check_output_dir(args.out)
    except ValueError as err:
        parser.error(str(err))
    _check_backend(parser, args.backend, args.workers, args.address)
    problems = _unavailable(list(dict.fromkeys([*variants, *(row.base for row in tuned)])))
    if problems:
        raise CLIError("\n".join(problems.values()))
    cells = sum(g.n_cells for g in grids)
    n = len({p.key for p in planned})
    print(
        f"{n} episodes ({cells} cells x {', '.join([*variants, *(r.label for r in tuned)])} x {args.seeds} "
        f"seed(s), {args.scenario}) into {args.out}",
        flush=True,
    )
    start = time.perf_counter()
    try:
        outcome = run_sweep(
            args.out,
            grids,
            variants,
            args.seeds,
            scenario=args.scenario,
            duration=args.duration,
            workers=args.workers,
            backend=args.backend,
            address=args.address,
            command_line=command_line(argv),
            sensors=args.sensors,
            tuned=tuned,
            first_seed=args.first_seed,
        )
    except ConnectionError as err:  # a Ray cluster that cannot be reached: a bad --address
        raise CLIError(str(err), EXIT_USAGE) from err
    except ExecutorUnavailable as err:  # e.g. a local Ray instance that would not stay on loopback
        raise CLIError(str(err)) from err
    return _summary(outcome, start)


def _cmd_demo(args, parser, argv) -> int:
    return _compare(
        parser,
        list(DEMO_SCENARIOS),
        list(BUILTIN_VARIANTS),
        1,
        args.out,
        args.workers,
        None,
        DEMO_PUSH_FORCES,
        argv,
        skip_unavailable=True,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(message)s")
    route_mujoco_warnings()  # to the log above, not to MUJOCO_LOG.TXT in the user's current directory
    if args.command != "view":  # every other command builds control stacks
        from solo_gym.validation import check_backend_env

        try:
            check_backend_env()
        except ValueError as err:
            print(f"solo-gym {args.command}: error: {err}", file=sys.stderr)
            return EXIT_USAGE
    try:
        with interrupts.watch():  # a Ctrl-C is told from a failure even where an extension mangles it
            return args.handler(args, args.subparser, argv)
    except CLIError as err:
        print(f"solo-gym {args.command}: error: {err}", file=sys.stderr)
        return err.code
    except KeyboardInterrupt:
        print("interrupted: finished episodes are kept; rerun the same command to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
