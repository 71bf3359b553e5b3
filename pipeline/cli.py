"""Command line: ``pipeline build | optimize | check | report | list | schema``.

Exit codes: 0 ok, 1 a check failed, 2 bad input (one line on stderr, no traceback).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from . import jsonio
from .errors import PipelineError

__all__ = ["main"]

EXIT_CODES = "exit status: 0 ok, 1 a check failed, 2 bad input"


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

    p = sub.add_parser("build", help="optimize, build CAD, export, check and report", epilog=EXIT_CODES)
    p.add_argument("spec", type=Path)
    p.add_argument("--out", type=Path, default=None, help="output directory (default out/<name>/)")
    p.add_argument("--gap", type=float, default=1e-6)
    p.add_argument("--templates", type=Path, action="append", default=[], help="extra templates directory")
    p.add_argument("--allow-interference", action="store_true",
                   help="write the output even if checks fail (still reported, and the exit status is still 1)")

    p = sub.add_parser("check", help="re-run the clearance checks on a built output directory", epilog=EXIT_CODES)
    p.add_argument("dir", type=Path)

    p = sub.add_parser("report", help="(re)write report.html / report.md of a built output directory", epilog=EXIT_CODES)
    p.add_argument("dir", type=Path)

    p = sub.add_parser("list", help="list the models with one line each", epilog=EXIT_CODES)
    p.add_argument("--models", type=Path, default=Path("models"))

    sub.add_parser("schema", help="print the spec's JSON Schema", epilog=EXIT_CODES)
    return ap


def _gap(v: float) -> float:
    if not (0 < v < 1):
        raise PipelineError(f"--gap: must be in (0, 1) (got {v})")
    return v


def cmd_optimize(args) -> int:
    from .optimizer import optimize
    from .spec import load_spec

    from .build import StepTimer

    mech = load_spec(args.spec)
    steps = StepTimer(args.quiet or args.json, args.verbose)
    res = steps.run("optimize", optimize, mech, gap=_gap(args.gap), progress=steps.progress("optimize"))
    js = res.to_json()
    if args.json:
        print(jsonio.dumps(js, indent=None))
        return 0
    if not args.quiet:
        print(summary_text(js))
    return 0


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
    for name, c in js["constraints"].items():
        lines.append(f"  constraint {name:<18} {c['value']:.4f} {c['sense']} {c['limit']:.4f}  {'ok' if c['satisfied'] else 'VIOLATED'}")
    for k, opt in enumerate(js.get("optimal_orientations", [])):
        lines.append(f"  optimal orientation {k + 1}: {opt['angle_deg']:.6f} deg (value {opt['value']:.6f})")
    lines.append("joints: " + ", ".join(f"{j} ({x:.3f}, {y:.3f})" for j, (x, y) in js["joints"].items()))
    return "\n".join(lines)


def cmd_build(args) -> int:
    from .build import build

    summary = build(args.spec, out=args.out, gap=_gap(args.gap), templates=args.templates,
                    allow_interference=args.allow_interference, quiet=args.quiet, verbose=args.verbose)
    if not args.quiet:
        print(summary.text)
    return summary.exit_code


def cmd_check(args) -> int:
    from .checks import run_checks

    result = run_checks(args.dir)
    if not args.quiet:
        print(result.text if hasattr(result, "text") else jsonio.dumps(result, indent=1, default=str))
    verdict = result.verdict if hasattr(result, "verdict") else result.get("verdict")
    return 0 if verdict in (True, "pass", "ok") else 1


def cmd_report(args) -> int:
    from .report import write_report

    path = write_report(args.dir)
    if not args.quiet:
        print(f"report: {path}")
    return 0


def model_summary(path: Path) -> str:
    """The first sentence of a model's leading comment (which may span several lines)."""
    import re

    words = []
    for line in path.read_text().splitlines():
        if not line.startswith("#"):
            if words:
                break
            continue
        words.append(line.lstrip("#").strip())
    text = " ".join(w for w in words if w)
    return re.split(r"(?<=[.!?])\s+(?=[A-Z(])", text, maxsplit=1)[0] if text else ""


def cmd_list(args) -> int:
    """One line per model: its name and the whole first sentence of its description."""
    for path in sorted(Path(args.models).glob("*.yaml")):
        print(f"{path.stem:<16} {model_summary(path)}".rstrip())
    return 0


def cmd_schema(args) -> int:
    from .spec import mechanism_json_schema

    print(json.dumps(mechanism_json_schema(), indent=2))
    return 0


COMMANDS = {"optimize": cmd_optimize, "build": cmd_build, "check": cmd_check, "report": cmd_report,
            "list": cmd_list, "schema": cmd_schema}


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return COMMANDS[args.cmd](args)
    except PipelineError as err:
        print(f"error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (| head): not an error of ours
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
