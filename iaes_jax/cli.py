"""The ``iaes`` command (also ``python -m iaes_jax``).

jax is imported only after the arguments are parsed, so ``--devices N`` can set
the number of CPU host devices before jax starts.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import warnings

from .analysis.summary import run_label
from .errors import IaesError, UsageError


def _pose(text: str):
    try:
        x, y, heading = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected x,y,heading_deg (m, m, degrees), got '{text}'") from None
    return x, y, math.radians(heading)


def _on_off(text: str) -> bool:
    if text not in ("on", "off"):
        raise argparse.ArgumentTypeError(f"expected on or off, got '{text}'")
    return text == "on"


IMAGE_SUFFIXES = (".png", ".svg", ".pdf")



def output_path(text: str, flag: str, suffixes: tuple[str, ...] = ()):
    """``text`` as a path a command can write at the end, checked before anything is computed:
    its folder is created if missing; an unwritable folder or a wrong suffix is an error naming ``flag``."""
    from pathlib import Path

    path = Path(text)
    if suffixes and path.suffix.lower() not in suffixes:
        raise UsageError(f"{flag}: expected a file ending in {', '.join(suffixes)}, got '{text}'")
    if path.is_dir():
        raise UsageError(f"{flag}: expected a file, got the directory '{text}'")
    _writable_folder(path.parent, text, flag)
    return path


def _writable_folder(folder, text: str, flag: str) -> None:
    """Create ``folder`` (for the output ``text`` of ``flag``) if missing; a UsageError when it
    cannot be created or written."""
    import os

    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{flag}: cannot create the folder '{folder}' for '{text}': {exc.strerror}") from None
    if not os.access(folder, os.W_OK):
        raise UsageError(f"{flag}: the folder '{folder}' is not writable")


def store_dir(text: str, flag: str = "--out"):
    """``text`` as a result store directory a command can write, checked before anything is
    computed: not a file, and its parent folder creatable and writable."""
    import os
    from pathlib import Path

    path = Path(text)
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag}: expected a result store directory, got the file '{text}'")
    _writable_folder(path.parent, text, flag)
    if path.is_dir() and not os.access(path, os.W_OK):
        raise UsageError(f"{flag}: '{text}' is not writable")
    return path


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="iaes", description="iaes-jax: online, lifelong neuro-evolution of robot controllers (iAES, iAES-HoF, "
        "the (1+1)-online EA) as batched JAX programs. `iaes COMMAND --help` for each command.",
        epilog="start with: iaes sweep quickstart --out results/quickstart")
    sub = parser.add_subparsers(dest="command", required=True)

    sub.add_parser("envs", help="list the shipped arenas")

    show = sub.add_parser("show", help="draw a top view of an arena")
    show.add_argument("arena", help="arena name (see `iaes envs`) or path to a .toml file")
    show.add_argument("--out", required=True, help="image file (.png, .svg or .pdf)")
    show.add_argument("--pose", type=_pose, default=None,
                      help="robot pose x,y,heading_deg (default: 0.3 W, 0.3 H, 45 deg)")
    show.add_argument("--task", default="pt-oa", help="oa (light off) or pt-oa (light on)")

    roll = sub.add_parser("rollout", help="a vmapped rollout of random controllers, with its throughput")
    roll.add_argument("arena", nargs="?", default="webots_epuck", help="arena name or .toml path")
    roll.add_argument("--task", default="pt-oa", help="oa or pt-oa")
    roll.add_argument("--controllers", type=int, default=1000, help="random controllers (runs) in the batch")
    roll.add_argument("--steps", type=int, default=20, help="control steps per controller")
    roll.add_argument("--repeats", type=int, default=5, help="timed repetitions after the compile")
    roll.add_argument("--seed", type=int, default=0)
    roll.add_argument("--noise", type=_on_off, default=True, help="sensor noise on|off")
    roll.add_argument("--speed-source", default="wheels", choices=["wheels", "body", "commanded"],
                      help="what the speeds in fO measure (default: wheels, as the encoders measure them)")
    roll.add_argument("--devices", type=int, default=None,
                      help="CPU host devices to shard the runs over (default: one per core)")
    roll.add_argument("--json", action="store_true", help="print one JSON line instead of text")

    run = sub.add_parser("run", help="lifelong-learning runs of one or more algorithms, with a summary")
    run.add_argument("--arena", default="webots_epuck", help="arena name or .toml path")
    run.add_argument("--task", default="pt-oa", help="oa or pt-oa")
    run.add_argument("--algo", action="append", default=None,
                     help="one-plus-one, iaes or iaes-hof (repeat to compare; default iaes-hof)")
    run.add_argument("--generations", type=int, default=600)
    run.add_argument("--replicates", type=int, default=10)
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="parameter override, applied to every --algo that has the key (see `iaes params`)")
    run.add_argument("--steps", type=int, default=20, help="control steps T per generation")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--noise", type=_on_off, default=True, help="sensor noise on|off")
    run.add_argument("--speed-source", default="wheels", choices=["wheels", "body", "commanded"],
                     help="what the speeds in fO measure (default: wheels, as the encoders measure them)")
    run.add_argument("--devices", type=int, default=None, help="CPU host devices (default: one per core)")
    run.add_argument("--out", default=None, help="keep the runs in this result store directory (as `iaes sweep`)")
    run.add_argument("--force", action="store_true", help="replace a store that holds something else")
    run.add_argument("--no-progress", action="store_true", help="no progress display on stderr")

    sw = sub.add_parser("sweep", help="run a sweep file into a result store (resumable)",
                        epilog="exit status: 0 complete; 1 incomplete (re-run to resume); 2 error (one line on "
                        "stderr); 3 complete, but some runs' records hold NaN or inf (named on stderr)")
    sw.add_argument("file", help="sweep file (see sweeps/)")
    sw.add_argument("--out", default=None, help="result store directory (required unless --dry-run)")
    sw.add_argument("--dry-run", action="store_true", help="print the runs, compile groups and an estimate")
    sw.add_argument("--devices", type=int, default=None, help="CPU host devices (default: one per core)")
    sw.add_argument("--chunk-runs", type=int, default=2048, help="at most this many runs per compiled batch")
    sw.add_argument("--force", action="store_true", help="replace a store that holds a different sweep")
    sw.add_argument("--no-progress", action="store_true", help="no progress display on stderr")
    sw.add_argument("--process-id", type=int, default=None, help="this process (default $JAX_PROCESS_ID or 0)")
    sw.add_argument("--num-processes", type=int, default=None,
                    help="processes sharing the sweep (default $JAX_NUM_PROCESSES or 1)")
    sw.add_argument("--coordinator", default=None,
                    help="HOST:PORT of process 0 (default $JAX_COORDINATOR_ADDRESS)")

    rr = sub.add_parser("rerun", help="re-run one run of a store alone and compare its records")
    rr.add_argument("store", help="result store directory")
    rr.add_argument("run_id", type=int, help="run id (see the store's manifest.json)")

    cmp_ = sub.add_parser("compare", help="compare groups of a store's runs on a metric, with statistics")
    cmp_.add_argument("store", nargs="+", help="result store directory (several: compared as one)")
    cmp_.add_argument("--by", default=None, help="grouping key(s), comma-separated: a parameter or algorithm")
    cmp_.add_argument("--factorial", default=None, metavar="KEYS",
                      help="instead of --by: an n-way analysis of these grid keys with their interactions "
                      "(aligned rank transform ANOVA; needs statsmodels)")
    cmp_.add_argument("--within", default="", help="compare separately within each value of these keys")
    cmp_.add_argument("--metric", default="final", help="final | auc | regions | recovery")
    cmp_.add_argument("--last", type=int, default=100, help="generations averaged by --metric final")
    cmp_.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    cmp_.add_argument("--csv", default=None, help="CSV file (default: beside the store)")

    sen = sub.add_parser("sensitivity", help="global sensitivity indices (SALib) of a store's [sensitivity] samples")
    sen.add_argument("store", help="result store directory of a sweep with a [sensitivity] section")
    sen.add_argument("--metric", default="final", help="final | auc | regions | recovery")
    sen.add_argument("--last", type=int, default=100, help="generations averaged by --metric final")
    sen.add_argument("--seed", type=int, default=1, help="seed of SALib's bootstrap (>= 1)")
    sen.add_argument("--csv", default=None, help="CSV file (default: beside the store)")
    sen.add_argument("--plot", default=None, help="also draw the indices with their 95 %% intervals (.png, .svg, .pdf)")

    plt_ = sub.add_parser("plot", help="learning curves of a store's runs with 95 %% bands; a heatmap or a "
                          "metric against a parameter")
    plt_.add_argument("store", nargs="+", help="result store directory (several: plotted together)")
    plt_.add_argument("--by", default="algorithm", help="one curve (--versus: one line) per value of these keys")
    plt_.add_argument("--within", default="", help="one panel per value of these keys (curves only)")
    plt_.add_argument("--heatmap", default=None, metavar="KEY1,KEY2",
                      help="instead of curves: the mean --metric per cell of two keys, CI and n in each cell")
    plt_.add_argument("--versus", default=None, metavar="KEY",
                      help="instead of curves: --metric against KEY, one line per --by value, with 95 %% CIs")
    plt_.add_argument("--metric", default=None,
                      help="curves: fitness (default) | regions | sigma | light | contacts; --heatmap / --versus: "
                      "final (default) | auc | regions | recovery")
    plt_.add_argument("--last", type=int, default=100, help="generations averaged by --metric final")
    plt_.add_argument("--seed", type=int, default=0, help="seed of the bootstrap (--heatmap / --versus)")
    plt_.add_argument("--window", type=int, default=10, help="smoothing window (generations)")
    plt_.add_argument("--band", default="t", help="t or bootstrap")
    plt_.add_argument("--out", required=True, help="image file (.png, .svg or .pdf)")

    rep = sub.add_parser("replay", help="re-run one stored run with a trace and draw its path")
    rep.add_argument("store", help="result store directory")
    rep.add_argument("run_id", type=int)
    rep.add_argument("--frozen", type=int, default=0, help="then N generations without learning")
    rep.add_argument("--out", required=True, help="image file (.png, .svg or .pdf)")

    bl = sub.add_parser("baseline", help="an offline-optimised controller, evaluated with the online protocol",
                        epilog="exit status: 0 done; 2 error (one line on stderr); 3 done, but some runs' records "
                        "hold NaN or inf (named on stderr)")
    bl.add_argument("--method", default="es", help="es (OpenAI-ES with optax.adam) or ppo (not available)")
    bl.add_argument("--arena", default="webots_epuck")
    bl.add_argument("--task", default="pt-oa")
    bl.add_argument("--budget-generations", type=int, default=600,
                    help="robot-time budget: that of one online run of this many generations")
    bl.add_argument("--budget-multiplier", default="1", help="comma-separated multiples of the budget, e.g. 1,10,100")
    bl.add_argument("--replicates", type=int, default=30)
    bl.add_argument("--population", type=int, default=32, help="ES episodes per iteration (even)")
    bl.add_argument("--steps", type=int, default=20, help="control steps T per episode / evaluation")
    bl.add_argument("--seed", type=int, default=0)
    bl.add_argument("--out", required=True, help="result store directory")
    bl.add_argument("--force", action="store_true", help="replace a store that holds something else")
    bl.add_argument("--no-progress", action="store_true", help="no progress display on stderr")

    bn = sub.add_parser("bench", help="throughput of the lifelong workload (one JSON line per measurement)")
    bn.add_argument("--arena", default="webots_epuck")
    bn.add_argument("--task", default="pt-oa")
    bn.add_argument("--algo", default="iaes-hof")
    bn.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="parameter override")
    bn.add_argument("--runs", type=int, default=2048)
    bn.add_argument("--generations", type=int, default=100)
    bn.add_argument("--steps", type=int, default=20, help="control steps T per generation")
    bn.add_argument("--devices", type=int, default=None, help="CPU host devices (default: one per core)")
    bn.add_argument("--noise", type=_on_off, default=True)
    bn.add_argument("--backend", default="jax", choices=["jax", "numpy", "python", "all"],
                    help="numpy/python also run jax and print the ratio")
    bn.add_argument("--profile", action="store_true",
                    help="also time the workload with each part stubbed out (part = whole minus stubbed)")
    bn.add_argument("--reference-runs", type=int, default=None,
                    help="runs for the numpy (default 512) and python (default 8) backends")
    bn.add_argument("--no-progress", action="store_true", help="no progress display on stderr")

    ex = sub.add_parser("export", help="a stored run's champions as JSON or a standalone Webots e-puck controller")
    ex.add_argument("store", help="result store directory")
    ex.add_argument("run_id", type=int, help="run id (see the store's manifest.json)")
    ex.add_argument("--format", default="json", help="json (one file) or webots (a controller directory)")
    ex.add_argument("--out", required=True, help="the JSON file, or the controller directory controllers/NAME")
    ex.add_argument("--force", action="store_true", help="replace an existing --out")

    for computing in (roll, run, sw, rr, rep, bl, bn):
        computing.add_argument("--no-cache", action="store_true",
                               help="no persistent compilation cache (default: on, see `iaes cache info`)")

    ca = sub.add_parser("cache", help="the persistent compilation cache: where, how big (info) or empty it (clear)")
    ca.add_argument("action", choices=["info", "clear"], help="info: directory, size, entries, on or off; "
                    "clear: remove every entry and measured throughput, without asking")

    prm = sub.add_parser("params", help="list the algorithms (plugins too), or one algorithm's parameters and defaults")
    prm.add_argument("algo", nargs="?", default=None,
                     help="one-plus-one, iaes, iaes-hof, offline-es or a plugin's algorithm (none: list them)")
    prm.add_argument("--generations", type=int, default=None, metavar="G",
                     help="say which parameters cannot act in runs of G generations (e.g. max_regions >= G: no "
                          "region is ever evicted)")
    return parser


@contextlib.contextmanager
def _plugin_warnings_on_one_line(command: str):
    """A plugin that cannot be loaded (``iaes_jax.algos.PluginWarning``) is said on one line of
    stderr, ``iaes COMMAND: warning: ...``, like an error; other warnings as Python shows them."""
    with warnings.catch_warnings():
        shown = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            if category.__name__ == "PluginWarning":  # by name: importing algos here would start jax
                print(f"iaes {command}: warning: {str(message).removeprefix('iaes_jax: ')}", file=sys.stderr)
            else:
                shown(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        yield


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from .cache import use_cache
    from .devices import use_host_devices

    if getattr(args, "no_cache", False):
        use_cache(False)  # before anything imports jax
    try:
        use_host_devices(getattr(args, "devices", None))  # before anything imports jax
    except IaesError as exc:
        print(f"iaes {args.command}: error: {exc}", file=sys.stderr)
        return 2
    try:
        with _plugin_warnings_on_one_line(args.command):
            code = COMMANDS[args.command](args)
        sys.stdout.flush()  # inside the try: a reader that left is a BrokenPipeError here, not at exit
        return code
    except IaesError as exc:  # SpecError, ConfigError, StoreError, AnalysisError, DeviceError, ExportError
        print(f"iaes {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `iaes ... | head`: the reader left; stop quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


def cmd_envs(args) -> int:
    from .arena.spec import builtin_arenas, load_arena

    for name, path in builtin_arenas().items():
        spec = load_arena(path)
        print(f"{name:14s} {spec.description}")
        print(f"{'':14s} {spec.size[0]:g} x {spec.size[1]:g} m, {len(spec.boxes)} boxes, robot radius "
              f"{spec.robot_radius:g} m, IR {spec.ir_kind} ({', '.join(s.name for s in spec.ir_sensors)}), "
              f"light sensor reads {spec.light_kind}")
        print(f"{'':14s} {path}")
        if spec.assumed:
            print(f"{'':14s} assumed: {', '.join(spec.assumed)}")
    return 0


def _arena_for_task(arena: str, task_name: str, noise: bool = True):
    from .arena.model import arena_params, arena_static
    from .arena.spec import load_arena
    from .tasks import get_task

    spec = load_arena(arena)
    task = get_task(task_name)
    return spec, arena_static(spec), task.arena(arena_params(spec, noise=noise)), task


def cmd_show(args) -> int:
    from .arena.draw import draw_arena
    from .arena.placement import pose_problem

    output_path(args.out, "--out", IMAGE_SUFFIXES)
    spec, static, params, _ = _arena_for_task(args.arena, args.task)
    pose = args.pose or (0.3 * spec.size[0], 0.3 * spec.size[1], math.radians(45.0))
    problem = pose_problem(pose, params, static)
    if problem:
        raise UsageError(f"--pose: expected a pose where the robot (radius {static.robot_radius:g} m) is clear of "
                         f"the walls and boxes, got x={pose[0]:g}, y={pose[1]:g} ({problem})")
    draw_arena(params, static, pose, f"{spec.name} ({args.task})", args.out)
    print(f"wrote {args.out}")
    return 0


def cmd_rollout(args) -> int:
    from .bench import rollout_throughput

    report = rollout_throughput(args.arena, args.task, args.controllers, args.steps, args.repeats, args.seed,
                                args.noise, args.speed_source)
    if args.json:
        print(json.dumps(report))
        return 0
    print(f"{report['controllers']} random controllers x {report['steps']} control steps ({report['substeps']} "
          f"sub-steps each) on {report['arena']}, task {report['task']}, noise {'on' if args.noise else 'off'}, "
          f"{report['devices']} {report['backend']} device(s)")
    print(f"  fitness F: mean {report['fitness_mean']:.3f}, best {report['fitness_max']:.3f}; "
          f"sub-steps in contact: mean {report['contacts_mean']:.1f} of {report['steps'] * report['substeps']}")
    print(f"  compile + first run {report['compile_s']:.2f} s; best of {args.repeats}: {report['best_s'] * 1e3:.1f} ms "
          f"= {report['control_steps_per_s']:,} control steps/s ({report['substeps_per_s']:,} physics sub-steps/s, "
          f"{report['robot_s_per_wall_s']:,} robot-seconds per second); peak RSS {report['peak_rss_mib']} MiB")
    return 0


def _overrides(pairs: list[str]) -> dict:
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"--set: expected KEY=VALUE, got '{pair}'")
        out[key.strip()] = value.strip()
    return out


def configs_for(names: list[str], overrides: dict):
    from .algos import configure_each

    return configure_each(names, overrides, "--set")


def cmd_run(args) -> int:
    overrides = _overrides(args.set)
    configs = configs_for(args.algo or ["iaes-hof"], overrides)
    if args.out:  # a store: the runs as a generated sweep, through the sweep machinery
        store_dir(args.out)
        from .sweep.generate import run_sweep_spec
        from .sweep.runner import run_sweep

        spec = run_sweep_spec([c.name for c in configs], [{k: c.params[k] for k in overrides if k in c.params}
                                                          for c in configs], args.arena, args.task, args.generations,
                              args.replicates, args.seed, args.steps, args.noise, args.speed_source)
        result = run_sweep(spec, args.out, force=args.force, progress=not args.no_progress)
        return _flag_nonfinite(args, report_store(args.out, result["fingerprint"]))
    from .arena.spec import load_arena
    from .batch import run

    spec = load_arena(args.arena)
    results = run(configs, arena=spec, task=args.task, generations=args.generations, replicates=args.replicates,
                  seed=args.seed, steps=args.steps, noise=args.noise, devices=args.devices,
                  speed_source=args.speed_source, progress=not args.no_progress)
    from .analysis.summary import group_rows, markdown

    t = results.timings
    print(f"{spec.name}, task {args.task}, {args.generations} generations x {args.steps} control steps, "
          f"{args.replicates} replicates, seed {args.seed}; {t['runs']} runs on {t['devices']} device(s)")
    labels = [run["algorithm"] for run in results.runs]
    print(markdown(group_rows(labels, results.records, args.generations), args.generations))
    print(f"compile {t['compile_s']:.1f} s, run {t['run_s']:.1f} s = {t['control_steps_per_s']:,.0f} control steps/s")
    return 0


def cmd_params(args) -> int:
    from .algos import algorithm_table, configure, inert_parameters, parameter_ranges, parameter_table, when_acts

    if args.algo is None:
        rows = [(name, family, ", ".join(f"{k}={v}" for k, v in preset.items()) or "-", origin)
                for name, family, preset, origin in algorithm_table()]
        widths = [max(len(r[i]) for r in rows + [("algorithm", "family", "preset", "")]) for i in range(3)]
        print(f"{'algorithm':{widths[0]}s}  {'family':{widths[1]}s}  {'preset':{widths[2]}s}  from")
        for name, family, preset, origin in rows:
            print(f"{name:{widths[0]}s}  {family:{widths[1]}s}  {preset:{widths[2]}s}  {origin}")
        print("`iaes params ALGO` lists an algorithm's parameters; plugins: docs/extending.md")
        return 0
    ranges = parameter_ranges(args.algo)
    rows = [(key, str(default), ranges[key], doc) for key, default, doc in parameter_table(args.algo)]
    widths = [max(len(r[i]) for r in rows + [("parameter", "default", "accepts", "")]) for i in range(3)]
    print(f"{'parameter':{widths[0]}s}  {'default':{widths[1]}s}  {'accepts':{widths[2]}s}  meaning [provenance]")
    for key, default, accepts, doc in rows:
        print(f"{key:{widths[0]}s}  {default:{widths[1]}s}  {accepts:{widths[2]}s}  {doc}")
    acts = when_acts(args.algo)
    if acts:
        print("\nwhen each can act (docs/algorithms.md):")
        for key, _, _, _ in rows:
            print(f"  {key:{widths[0]}s}  {acts.get(key, '-')}")
    if args.generations is not None:
        from .limits import run_integer_problems

        for _, expected in run_integer_problems(generations=args.generations):
            raise UsageError(f"--generations: expected {expected}, got {args.generations}")
    inert = inert_parameters(configure(args.algo), args.generations)
    if inert:
        over = "" if args.generations is None else f", over {args.generations} generations"
        print(f"\nat the defaults of {configure(args.algo).name}{over}:")
        for key, _, _, _ in rows:
            if key in inert:
                what = "cannot act" if inert[key].level == "inert" else "acts only rarely"
                print(f"  {key:{widths[0]}s}  {what}: {inert[key].reason}")
    return 0


def _processes(args):
    """``(process_id, num_processes, coordinator)`` from the flags or JAX's environment variables."""
    import os

    pid = args.process_id if args.process_id is not None else int(os.environ.get("JAX_PROCESS_ID", 0))
    n = args.num_processes if args.num_processes is not None else int(os.environ.get("JAX_NUM_PROCESSES", 1))
    coordinator = args.coordinator or os.environ.get("JAX_COORDINATOR_ADDRESS")
    if n < 1 or not 0 <= pid < n:
        raise UsageError(f"--process-id / --num-processes: expected 0 <= process id < processes, got {pid} of {n}")
    if n > 1 and not coordinator:
        raise UsageError("--coordinator: expected HOST:PORT of process 0 when --num-processes > 1")
    return pid, n, coordinator


def cmd_sweep(args) -> int:
    from .sweep.spec import load_sweep

    spec = load_sweep(args.file)  # the whole file is validated before anything else
    pid, n_proc, coordinator = _processes(args)
    if args.dry_run:
        import jax

        from .sweep.runner import dry_run_report

        print(dry_run_report(spec, args.chunk_runs, jax.local_device_count()))
        return 0
    if not args.out:
        raise UsageError("--out: expected a result store directory (or --dry-run)")
    store_dir(args.out)
    if n_proc > 1:
        import jax

        jax.distributed.initialize(coordinator_address=coordinator, num_processes=n_proc, process_id=pid)
    from .sweep.runner import run_sweep

    result = run_sweep(spec, args.out, chunk_runs=args.chunk_runs, force=args.force, process_id=pid,
                       num_processes=n_proc, progress=not args.no_progress)
    if pid != 0:
        print(f"process {pid}: {len(result['chunks'])} chunk(s) written to {args.out}")
        return 0
    if result["status"] != "complete":
        print(f"{args.out}: incomplete ({len(result['missing_chunks'])} chunks missing); re-run to resume",
              file=sys.stderr)
        return 1
    return _flag_nonfinite(args, report_store(args.out, result["fingerprint"]))


NONFINITE_EXIT = 3  # `iaes sweep` / `iaes baseline`: complete, but some runs' records hold NaN or inf
_RUNS_SHOWN = 10


def _flag_nonfinite(args, store) -> int:
    """Exit status 0, or :data:`NONFINITE_EXIT` with the runs whose records hold NaN or inf
    named on stderr (:func:`~.store.nonfinite_runs`)."""
    from .store import nonfinite_runs

    bad = nonfinite_runs(store)
    if not bad:
        return 0
    named = [f"{run} ({', '.join(fields)})" for run, fields in bad.items()]
    more = f", and {len(named) - _RUNS_SHOWN} more" if len(named) > _RUNS_SHOWN else ""
    print(f"iaes {args.command}: {store.root}: NaN or inf in the records of {len(bad)} run(s): run "
          + ", ".join(named[:_RUNS_SHOWN]) + more, file=sys.stderr)
    return NONFINITE_EXIT


def report_store(root, fingerprint: str | None = None):
    """Print the finished store's report (:func:`~.analysis.report.report_store`); returns the store."""
    from .analysis.report import report_store as report

    store, text = report(root, fingerprint)
    print(text)
    return store


def cmd_rerun(args) -> int:
    from .store import ComputeVersionError
    from .sweep.runner import rerun

    try:
        identical, fields, run = rerun(args.store, args.run_id)
    except ComputeVersionError as exc:
        print(f"iaes rerun: {exc}", file=sys.stderr)
        return 4
    print(f"run {args.run_id}: {run_label(run)}, replicate {run['replicate']}")
    if identical:
        print(f"identical: all {len(fields)} record fields match the store bit for bit")
        return 0
    print("DIFFERENT: " + ", ".join(k for k, same in fields.items() if not same))
    return 1


def _keys(text: str) -> list[str]:
    return [k.strip() for k in text.split(",") if k.strip()]


def cmd_compare(args) -> int:
    from pathlib import Path

    from .store import merge_stores, open_store

    by, within, factors = _keys(args.by or ""), _keys(args.within), _keys(args.factorial or "")
    if args.by is not None and args.factorial is not None:
        raise UsageError("--by / --factorial: expected one of them, got both")
    if not by and not factors:
        raise UsageError("--by: expected at least one key (or --factorial KEYS)")
    what = f"factorial-{'-'.join(factors)}" if factors else f"by-{'-'.join(by)}"
    name = f"compare-{args.metric}-{what}" + (f"-within-{'-'.join(within)}" if within else "") + ".csv"
    first = Path(args.store[0])
    path = output_path(args.csv, "--csv", (".csv",)) if args.csv else first.resolve().parent / f"{first.name}-{name}"
    store = merge_stores([open_store(s) for s in args.store])
    if factors:
        from .analysis import factorial

        results = factorial.factorial_store(store, factors, within, args.metric, args.last)
        print(factorial.markdown(results))
        factorial.write_csv(results, path)
    else:
        from .analysis.compare import compare_store, markdown, write_csv

        blocks = compare_store(store, by, within, args.metric, args.last, args.seed)
        print(markdown(blocks, by))
        write_csv(blocks, path)
    print(f"wrote {path}")
    return 0


def cmd_sensitivity(args) -> int:
    from pathlib import Path

    from .analysis.sensitivity import check_csv_path, markdown, plot_indices, store_indices, write_csv
    from .store import open_store

    if args.seed < 1:
        raise UsageError(f"--seed: expected an integer >= 1 (SALib ignores a seed of 0), got {args.seed}")
    root = Path(args.store)
    name = f"sensitivity-{args.metric}" + (f"-last{args.last}" if args.metric == "final" else "") + ".csv"
    path = output_path(args.csv, "--csv", (".csv",)) if args.csv else root.resolve().parent / f"{root.name}-{name}"
    check_csv_path(path)
    plot = output_path(args.plot, "--plot", IMAGE_SUFFIXES) if args.plot else None
    store = open_store(root)
    blocks = store_indices(store, args.metric, args.last, args.seed)
    print(markdown(blocks))
    write_csv(blocks, path)
    print(f"wrote {path}")
    if plot is not None:
        plot_indices(blocks, str(plot), f"{store.manifest['sweep']['name']}: sensitivity of --metric {args.metric}")
        print(f"wrote {plot}")
    return 0


def cmd_plot(args) -> int:
    from .store import merge_stores, open_store

    if args.window < 1:
        raise UsageError(f"--window: expected an integer >= 1, got {args.window}")
    if args.heatmap is not None and args.versus is not None:
        raise UsageError("--heatmap / --versus: expected one of them, got both")
    output_path(args.out, "--out", IMAGE_SUFFIXES)
    store = merge_stores([open_store(s) for s in args.store])
    sweep = store.manifest["sweep"]
    if args.heatmap is not None or args.versus is not None:
        return _plot_cells(args, store, sweep["name"])
    from .analysis.curves import YLABELS, plot_panels, store_panels

    metric = args.metric or "fitness"
    panels, unrecorded = store_panels(store, _keys(args.by), _keys(args.within), metric)
    if unrecorded:
        print(f"left out of --metric {metric} (not recorded for them): {', '.join(unrecorded)}")
    plot_panels(panels, args.out, f"{sweep['name']}: {metric}, mean and 95 % band ({args.band}) over runs",
                YLABELS[metric], xlabel=f"generation ({sweep['steps']} control steps)", window=args.window,
                phase_starts=store.phase_starts, band_kind=args.band)
    print(f"wrote {args.out}")
    return 0


def _plot_cells(args, store, name: str) -> int:
    """``iaes plot --heatmap`` / ``--versus``: the figure, and its notes (pooling, left out) on stdout."""
    from .analysis import cells

    if args.within:
        raise UsageError("--within: expected no --within with --heatmap or --versus (other keys are pooled)")
    metric = args.metric or "final"
    if args.heatmap is not None:
        panels = cells.heatmap_data(store, _keys(args.heatmap), metric, args.last, args.seed)
        cells.draw_heatmap(panels, args.out, f"{name}: mean per cell, bootstrap 95 % CI, n independent values")
    else:
        keys = _keys(args.versus)
        if len(keys) != 1:
            raise UsageError(f"--versus: expected one key, got '{args.versus}'")
        panels = cells.versus_data(store, keys[0], _keys(args.by), metric, args.last, args.seed)
        cells.draw_versus(panels, args.out, f"{name}: mean and bootstrap 95 % CI per value of {keys[0]}")
    for note in panels[0]["notes"]:
        print(note)
    print(f"wrote {args.out}")
    return 0


def cmd_replay(args) -> int:
    from .analysis.replay import draw_replay, replay

    output_path(args.out, "--out", IMAGE_SUFFIXES)
    result = replay(args.store, args.run_id, args.frozen)
    run = result.run
    f = result.records["fitness"]
    print(f"run {run['id']}: {run_label(run)}, replicate {run['replicate']}: recomputed "
          + ("bit-identical to the store" if result.matches_store else "DIFFERENT from the store"))
    print(f"  learning: {len(f)} generations, mean F first 50 = {f[:50].mean():.3f}, "
          f"last 100 = {f[-100:].mean():.3f}; {len(result.regions)} active regions at the end")
    for r in result.regions:
        print(f"    region {r['index']}: paratope ({', '.join(f'{v:.2f}' for v in r['paratope'])}), "
              f"{r['visits']} visits, {r['antibodies']} antibodies")
    if result.frozen_fitness is not None:
        print(f"  frozen: {len(result.frozen_fitness)} generations, champions only: "
              f"mean F = {result.frozen_fitness.mean():.3f} (sd {result.frozen_fitness.std():.3f})")
    draw_replay(result, args.store, args.out)
    print(f"wrote {args.out}")
    return 0 if result.matches_store else 1


def cmd_bench(args) -> int:
    from .bench import bench_jax, bench_reference

    for flag in ("runs", "generations", "steps"):
        if getattr(args, flag) < 1:
            raise UsageError(f"--{flag}: expected an integer >= 1, got {getattr(args, flag)}")
    configs_for([args.algo], _overrides(args.set))  # validate before anything compiles
    jax_result = bench_jax(args.arena, args.task, args.algo, args.runs, args.generations, args.steps, args.noise,
                           _overrides(args.set), progress=not args.no_progress)
    print(json.dumps(jax_result))
    others = {"numpy": ["numpy"], "python": ["python"], "all": ["numpy", "python"]}.get(args.backend, [])
    for backend in others:
        runs = args.reference_runs or (512 if backend == "numpy" else 8)
        result = bench_reference(args.arena, args.task, runs, args.steps, args.noise, backend == "python")
        result["jax_ratio"] = jax_result["control_steps_per_s"] / result["control_steps_per_s"]
        print(json.dumps(result))
    if args.profile:
        from .bench import bench_parts

        for line in bench_parts(args.arena, args.task, args.algo, args.runs, args.generations, args.steps,
                                args.noise, _overrides(args.set)):
            print(json.dumps(line))
    return 0


def cmd_baseline(args) -> int:
    from .baselines.run import check_method
    from .sweep.generate import baseline_sweep_spec
    from .sweep.runner import run_sweep

    check_method(args.method)  # before importing brax or compiling anything
    store_dir(args.out)
    try:
        multipliers = [float(m) for m in args.budget_multiplier.split(",") if m.strip()]
    except ValueError:
        raise UsageError(f"--budget-multiplier: expected numbers like 1,10,100, got '{args.budget_multiplier}'") from None
    if not multipliers:
        raise UsageError(f"--budget-multiplier: expected numbers like 1,10,100, got '{args.budget_multiplier}'")
    spec = baseline_sweep_spec(args.method, args.arena, args.task, args.budget_generations, args.replicates,
                               multipliers, args.seed, args.steps, args.population)  # validates every value
    result = run_sweep(spec, args.out, force=args.force, progress=not args.no_progress)
    return _flag_nonfinite(args, report_store(args.out, result["fingerprint"]))


def cmd_export(args) -> int:
    from .export import EXPORT_FILE, champions, export_from_store

    path, run, family, state = export_from_store(args.store, args.run_id, args.format, args.out, args.force)
    if family == "one_plus_one":
        what = "1 champion ((1+1)-online EA)"
    elif family == "iaes":
        what = f"{int(state['regions.active'].sum())} active region(s)"
    else:
        what = f"{len(champions(family, state))} entry(ies) of the {family} family's archive"
    print(f"run {args.run_id}: {run_label(run)}, replicate {run['replicate']}: {what}")
    print(f"wrote {path}" + (f" (and {path.parent / EXPORT_FILE}); in Webots: copy {args.out} into the "
                             f"project's controllers/ and set the e-puck's controller to \"{path.parent.name}\""
                             if args.format == "webots" else ""))
    return 0


def cmd_cache(args) -> int:
    from .cache import OFF_ENV, cache_info, clear_cache

    if args.action == "clear":
        removed = clear_cache()
        print(f"removed {removed['entries']} compiled program(s), {removed['whole_programs']} compile group(s) "
              f"kept whole and {removed['calibrations']} measured throughput(s), {removed['bytes'] / 2**20:.1f} MiB, "
              f"from {removed['directory']}")
        return 0
    info = cache_info()
    print(f"directory: {info['directory']}")
    print("on" if info["enabled"] else f"off (${OFF_ENV} is set)")
    print(f"{info['entries']} compiled program(s), {info['whole_programs']} compile group(s) kept whole "
          f"(loaded without tracing), {info['bytes'] / 2**20:.1f} MiB; "
          f"{info['calibrations']} measured throughput(s) for `iaes sweep --dry-run`")
    return 0


COMMANDS = {"envs": cmd_envs, "show": cmd_show, "rollout": cmd_rollout, "run": cmd_run, "params": cmd_params,
            "sweep": cmd_sweep, "rerun": cmd_rerun, "compare": cmd_compare, "sensitivity": cmd_sensitivity,
            "plot": cmd_plot, "replay": cmd_replay,
            "bench": cmd_bench, "baseline": cmd_baseline,
            "export": cmd_export, "cache": cmd_cache}
