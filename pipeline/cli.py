"""Command line: ``pipeline build | optimize | accuracy | check | slice | report | list | schema | sweep``.

Exit codes: 0 ok, 1 a check failed, 2 bad input (one line on stderr, no traceback), 3 the search was
not certified and ``--require-certified`` was given, 130 interrupted (Ctrl-C, one line).
"""
from __future__ import annotations

import argparse
import errno
import json
import sys
import time
from pathlib import Path

from . import jsonio
from .errors import WRITE_ERRNOS, PipelineError

__all__ = ["main"]

EXIT_CODES = ("exit status: 0 ok, 1 a check failed, 2 bad input, 3 not certified (with --require-certified), "
              "130 interrupted")
#: The search stopped (time or box limit) before certifying the gap, and --require-certified was given.
EXIT_NOT_CERTIFIED = 3


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="pipeline",
        description="Optimal build pose, CAD and clearance proofs for planar mechanisms built fully assembled.",
        epilog=EXIT_CODES,
    )
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--quiet", "-q", action="store_true", help="print nothing but errors")
    common.add_argument("--verbose", "-v", action="store_true", help="print the time of every step")
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    _add = sub.add_parser
    sub.add_parser = lambda *a, **k: _add(*a, parents=[common], **k)  # --quiet/--verbose everywhere

    p = sub.add_parser("optimize", help="certified optimal build pose of a spec", epilog=EXIT_CODES)
    p.add_argument("spec", type=Path, help="mechanism spec (models/NAME.yaml)")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    p.add_argument("--gap", type=float, default=1e-6, help="relative optimality gap to certify (default 1e-6)")
    _search_options(p)

    p = sub.add_parser("build", help="optimize, build CAD, export, check and report", epilog=EXIT_CODES)
    p.add_argument("spec", type=Path)
    p.add_argument("--out", type=Path, default=None, help="output directory (default out/<name>/)")
    p.add_argument("--gap", type=float, default=1e-6)
    _search_options(p)
    p.add_argument("--templates", type=Path, action="append", default=[], help="extra templates directory")
    p.add_argument("--allow-interference", action="store_true",
                   help="write the output even if checks fail (still reported, and the exit status is still 1)")

    p = sub.add_parser("accuracy", help="how accurately the built mechanism's output point moves: proved worst "
                       "case and Monte Carlo", epilog=EXIT_CODES)
    p.add_argument("target", type=Path, metavar="SPEC|DIR", help="a spec with accuracy: (its build pose is searched) "
                   "or a built output directory (its pose.json and spec.yaml)")
    p.add_argument("--samples", type=int, default=100_000, help="Monte Carlo samples (default 100000; 0: none)")
    p.add_argument("--seed", type=int, default=0, help="Monte Carlo seed (default 0)")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    p.add_argument("--gap", type=float, default=1e-6, help="with SPEC: the pose search's gap (default 1e-6)")
    _search_options(p)

    p = sub.add_parser("check", help="verify a built output directory (hashes, STEP, meshes, pose, clearance), "
                       "or any STEP assembly's pairwise clearance", epilog=EXIT_CODES)
    p.add_argument("dir", type=Path, metavar="DIR|FILE.step", help="a built output directory, or a STEP file")
    p.add_argument("--clearance", type=float, default=None, metavar="C",
                   help="with FILE.step: the smallest gap (mm) any two solids may have (required there)")

    p = sub.add_parser("slice", help="slice a built output's 3MF with PrusaSlicer and check the G-code against its plan",
                       epilog=EXIT_CODES)
    p.add_argument("dir", type=Path)
    p.add_argument("--timeout", type=float, default=600.0, help="seconds the slicer may take (default 600)")

    p = sub.add_parser("report", help="(re)write report.html / report.md of a built output directory", epilog=EXIT_CODES)
    p.add_argument("dir", type=Path)

    p = sub.add_parser("list", help="list the models with one line each", epilog=EXIT_CODES)
    p.add_argument("--models", type=Path, default=Path("models"))

    sub.add_parser("schema", help="print the spec's JSON Schema", epilog=EXIT_CODES)

    p = sub.add_parser("sweep", help="every variant of a sweep file: results.parquet/.csv and sweep.html",
                       epilog=EXIT_CODES)
    p.add_argument("sweep", type=Path, help="sweep file (models/sweeps/NAME.yaml)")
    p.add_argument("--out", type=Path, default=None, help="output directory (default out/sweeps/<name>/)")
    p.add_argument("--resume", action="store_true", help="continue a stopped sweep: run only the variants not recorded")
    p.add_argument("--workers", type=int, default=None, help="local processes (default every core; 1 runs in this process)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", help="run on this Dask distributed scheduler (tcp://host:8786)")
    where.add_argument("--cluster", choices=["local"], help="start a Dask LocalCluster (of --workers processes)")
    p.add_argument("--build", type=int, default=0, metavar="K", help="fully build the best K variants into DIR/builds/")
    p.add_argument("--by", default=None, metavar="COLUMN", help="the column that ranks the best (default the sweep file's, objective)")
    return ap


def _search_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--time-limit", type=float, default=600.0, metavar="SECONDS",
                   help="stop the search when the command has run this long (default 600, set-up included); "
                        "the result then says NOT certified")
    p.add_argument("--require-certified", action="store_true",
                   help=f"exit {EXIT_NOT_CERTIFIED} (and write no output) unless the optimum is certified")


#: When this command started (set by :func:`main`): ``--time-limit`` counts from here, so it covers the
#: whole command.
_STARTED = time.monotonic()


def _time_limit(v: float) -> float:
    if not (0 < v <= 86400):
        raise PipelineError(f"--time-limit: must be in (0, 86400] seconds (got {v})")
    return v


def _deadline(v: float) -> float:
    """The ``time.monotonic()`` instant at which ``--time-limit`` seconds of this command are up."""
    return _STARTED + _time_limit(v)


def _not_certified(o: dict) -> str:
    from .optimizer.pose import not_certified_text

    return not_certified_text(o)


def _gap(v: float) -> float:
    if not (0 < v < 1):
        raise PipelineError(f"--gap: must be in (0, 1) (got {v})")
    return v


def cmd_optimize(args) -> int:
    from .accuracy import objective_clearances
    from .layers import same_layer_pairs
    from .optimizer import optimize
    from .spec import load_spec

    from .build import StepTimer

    mech = load_spec(args.spec)
    steps = StepTimer(args.quiet or args.json, args.verbose)
    res = steps.run("optimize", optimize, mech, gap=_gap(args.gap), same_layer=same_layer_pairs(mech),
                    clearance=objective_clearances(mech), time_limit=None, deadline=_deadline(args.time_limit),
                    progress=steps.progress("optimize"))
    js = res.to_json()
    code = EXIT_NOT_CERTIFIED if args.require_certified and not js["objective"]["certified"] else 0
    if args.json:
        print(jsonio.dumps(js, indent=None))
        return code
    if not args.quiet:
        print(summary_text(js))
    if not js["objective"]["certified"]:
        print(_not_certified(js["objective"]), file=sys.stderr if args.quiet else sys.stdout)
    return code


def summary_text(js: dict) -> str:
    o = js["objective"]
    lines = [f"{js['mechanism']}: objective ({o['kind']}) {o['value']:.6f} mm, certified lower bound "
             f"{o['lower_bound']:.6f} mm (gap {o['gap']:.2e}{'' if o['certified'] else ', NOT certified'})"]
    pose = js["pose"]
    lines.append("pose: psi %.4f deg" % pose["psi_deg"] + "".join(f", {k} {v:.4f} deg" for k, v in pose.get("inputs_deg", {}).items())
                 + (f", branch {pose['branch']}" if "branch" in pose else ""))
    for name, l in js["links"].items():
        if "pairs" in l:
            lines.append(f"  {name:<12} variability {l['variability']:.6f} mm over {len(l['pairs'])} pairs")
        else:
            lines.append(f"  {name:<12} L {l['nominal']:.3f}  D_min {l['d_min']:.6f}  D_max {l['d_max']:.6f}  variability {l['variability']:.6f} mm")
    for name, pr in js.get("prismatic", {}).items():
        offs = ", ".join(f"{j} {o['variability']:.6f}" for j, o in pr["offsets"].items())
        lines.append(f"  prismatic {name} on {pr['rail']}: offsets from the rail {offs} (sum {pr['variability']:.6f} mm, "
                     f"in {pr['rail']}'s variability)")
    for name, c in js["constraints"].items():
        lines.append(f"  constraint {name:<18} {c['value']:.4f} {c['sense']} {c['limit']:.4f}  {'ok' if c['satisfied'] else 'VIOLATED'}")
    for k, opt in enumerate(js.get("optimal_orientations", [])):
        lines.append(f"  optimal orientation {k + 1}: {opt['angle_deg']:.6f} deg (value {opt['value']:.6f})")
    lines.append("joints: " + ", ".join(f"{j} ({x:.3f}, {y:.3f})" for j, (x, y) in js["joints"].items()))
    return "\n".join(lines)


def cmd_accuracy(args) -> int:
    from . import fabrication
    from .accuracy import accuracy_json, accuracy_text, analyse
    from .errors import SpecError
    from .spec import load_spec

    if args.samples < 0:
        raise PipelineError(f"--samples: must be >= 0 (got {args.samples})")
    if args.target.is_dir():
        from .outputs import load_output_spec, read_json

        pose = read_json(args.target / "pose.json")
        if not isinstance(pose, dict) or not isinstance(pose.get("joints"), dict):
            raise PipelineError(f"{args.target}: no pose.json with joints (not a built output)", str(args.target))
        mech, src = load_output_spec(args.target, pose, read_json(args.target / "manifest.json"))
        positions = pose["joints"]
        if set(positions) != set(mech.joint_names) or not all(
                isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)
                for v in positions.values()):
            raise PipelineError(f"{args.target / 'pose.json'}: joints: expected [x, y] for every joint of {src}",
                                str(args.target))
        fab = fabrication.resolve(mech, check=False)
    else:
        from .build import search_pose

        mech = load_spec(args.target)
        if mech.accuracy is None:
            raise SpecError(args.target, "accuracy", "missing: name the output point "
                            "(accuracy: {point: {link: L, at: [x, y]}})")
        fab = fabrication.resolve(mech)
        res, _ = search_pose(mech, fab, _gap(args.gap), _deadline(args.time_limit))
        positions = res.positions
    if mech.accuracy is None:
        raise SpecError(mech.source, "accuracy", "missing: name the output point (accuracy: {point: {link: L, at: [x, y]}})")
    js = accuracy_json(analyse(mech, positions, fab, samples=args.samples, seed=args.seed))
    if args.json:
        print(jsonio.dumps(js, indent=None))
    elif not args.quiet:
        print(accuracy_text(mech.name, js))
    return 0


def cmd_build(args) -> int:
    from .build import build

    summary = build(args.spec, out=args.out, gap=_gap(args.gap), templates=args.templates,
                    allow_interference=args.allow_interference, quiet=args.quiet, verbose=args.verbose,
                    time_limit=None, deadline=_deadline(args.time_limit), require_certified=args.require_certified)
    if not args.quiet:
        print(summary.text)
    return summary.exit_code


def cmd_check(args) -> int:
    if args.dir.suffix.lower() in (".step", ".stp") and not args.dir.is_dir():
        return _check_step(args)
    if args.clearance is not None:
        raise PipelineError(f"--clearance: only with a STEP file ({args.dir} is not one)")
    from .verify import run_checks

    result = run_checks(args.dir)
    if not args.quiet:
        print(result.text if hasattr(result, "text") else jsonio.dumps(result, indent=1, default=str))
    verdict = result.verdict if hasattr(result, "verdict") else result.get("verdict")
    return 0 if verdict in (True, "pass", "ok") else 1


def _check_step(args) -> int:
    from .cad.step_check import check_step_file

    if args.clearance is None:
        raise PipelineError(f"--clearance: required with a STEP file ({args.dir})")
    res = check_step_file(args.dir, args.clearance)
    if not args.quiet:
        print(f"{args.dir}: {len(res['solids'])} solids, {len(res['pairs'])} pairs, clearance {args.clearance:g} mm: "
              f"{res['verdict']}")
        for p in res["pairs"]:
            why = ("OVERLAP" if p["overlap"] else "gap below clearance") if not p["ok"] else "ok"
            print(f"  {p['a']}-{p['b']}: common volume {p['common_volume']:.6g} mm^3, min distance "
                  f"{p['min_distance']:.6g} mm: {why}")
    return 0 if res["verdict"] == "pass" else 1


def cmd_slice(args) -> int:
    from .export import manifest
    from .outputs import read_json
    from .report import write_report
    from .slicer.roundtrip import SLICE_FILE, slice_output, summary_line, write_details
    from .verify import write_result

    d = args.dir
    if not (d / "plan.json").is_file():
        raise PipelineError(f"{d}: not a built output (no plan.json)", str(d))
    res = slice_output(d, timeout=args.timeout)
    ck = d / "checks.json"
    old = read_json(ck) if ck.is_file() else {}
    if not isinstance(old, dict):
        raise PipelineError(f"{ck}: cannot read as a JSON object", str(ck))
    write_result(d, dict(old, slice=write_details(d, res)))  # checks.json, re-hashed in the manifest
    manifest.refresh(d, [SLICE_FILE])  # named there, not hashed
    if (d / "report.html").is_file():
        write_report(d)
    if not args.quiet:
        print(summary_line(res))
        for f in res["failures"][1:]:
            print(f"  {f}")
    return 0 if res["verdict"] == "pass" else 1


def cmd_report(args) -> int:
    from .report import write_report

    path = write_report(args.dir)
    if not args.quiet:
        print(f"report: {path}")
    return 0


def model_summary(text: str) -> str:
    """The first sentence of a model's leading comment (which may span several lines)."""
    import re

    words = []
    for line in text.splitlines():
        if not line.startswith("#"):
            if words:
                break
            continue
        words.append(line.lstrip("#").strip())
    text = " ".join(w for w in words if w)
    return re.split(r"(?<=[.!?])\s+(?=[A-Z(])", text, maxsplit=1)[0] if text else ""


def cmd_list(args) -> int:
    """One line per model: its name and the whole first sentence of its description; a file that
    cannot be read gets one line on stderr (exit 2), the others are still listed."""
    d = Path(args.models)
    if not d.is_dir():
        raise PipelineError(f"--models: {d}: not a directory", str(d))
    code = 0
    for path in sorted(d.glob("*.yaml")):
        try:
            with open(path, "rb") as fh:
                head = fh.read(64 * 1024).decode("utf-8")
        except (OSError, UnicodeDecodeError) as e:
            why = f"not UTF-8 text (byte {e.start})" if isinstance(e, UnicodeDecodeError) else (e.strerror or str(e))
            print(f"error: {path}: {why}", file=sys.stderr)
            code = 2
            continue
        print(f"{path.stem:<16} {model_summary(head)}".rstrip())
    return code


def cmd_schema(args) -> int:
    from .spec import mechanism_json_schema

    print(json.dumps(mechanism_json_schema(), indent=2))
    return 0


def cmd_sweep(args) -> int:
    from .sweep import load_sweep, make_backend, run_sweep

    sweep = load_sweep(args.sweep)
    if args.build < 0:
        raise PipelineError(f"--build: must be >= 0 (got {args.build})")
    backend = make_backend(args.workers, args.scheduler, args.cluster)
    try:
        summary = run_sweep(sweep, args.out, backend=backend, resume=args.resume, build_best=args.build,
                            by=args.by, quiet=args.quiet)
    finally:
        backend.close()
    if not args.quiet:
        print(summary.text)
    return summary.exit_code


COMMANDS = {"optimize": cmd_optimize, "accuracy": cmd_accuracy, "build": cmd_build, "check": cmd_check, "slice": cmd_slice, "report": cmd_report,
            "list": cmd_list, "schema": cmd_schema, "sweep": cmd_sweep}


def _one_line(err: BaseException) -> str:
    text = str(err).replace("\n", " ")
    return text if len(text) <= 2000 else text[:1997] + "..."


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so the interpreter's last flush cannot fail again."""
    import os

    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main(argv: list[str] | None = None) -> int:
    """Run one command; every failure is one line on stderr (see the exit statuses above)."""
    global _STARTED
    _STARTED = time.monotonic()  # --time-limit counts from here
    interrupted = []
    try:
        import signal

        default = signal.getsignal(signal.SIGINT)

        def on_sigint(signum, frame):
            interrupted.append(signum)
            raise KeyboardInterrupt

        if default is signal.default_int_handler:
            signal.signal(signal.SIGINT, on_sigint)
    except ValueError:  # not the main thread: leave signals alone
        default = None
    try:
        args = _parser().parse_args(argv)
        code = COMMANDS[args.cmd](args)
        sys.stdout.flush()
        return code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BaseException as err:
        if interrupted:  # Ctrl-C inside an import shows up as ImportError (or anything else)
            print("interrupted", file=sys.stderr)
            return 130
        if isinstance(err, PipelineError):
            print(f"error: {_one_line(err)}", file=sys.stderr)
            return err.exit_code
        if isinstance(err, BrokenPipeError):  # the reader went away (| head): not an error of ours
            _silence_stdout()
            return 0
        if isinstance(err, OSError) and err.errno in WRITE_ERRNOS:  # full or read-only disk, stdout on /dev/full
            where = err.filename or ("stdout" if err.errno == errno.ENOSPC else "")
            _silence_stdout()
            print(f"error: {where + ': ' if where else ''}{err.strerror or err}", file=sys.stderr)
            return 2
        raise
    finally:
        if default is not None:
            import signal

            signal.signal(signal.SIGINT, default)




if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
