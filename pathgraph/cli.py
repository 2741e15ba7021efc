"""The ``pathgraph`` command line.

Exit codes: 0 success; 2 bad input (one line on stderr); 3 no feasible motion; 1 internal error.
"""
from __future__ import annotations

import argparse
import os
import sys

from .errors import InfeasibleError, PathgraphError

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_INFEASIBLE = 0, 1, 2, 3


class _Parser(argparse.ArgumentParser):
    def error(self, message):          # one line, exit 2, like every other bad input
        sys.stderr.write(f"pathgraph: {message}\n")
        sys.exit(EXIT_INPUT)


def _demo(args) -> int:
    from .demo import run_demo
    out = args.out
    if os.path.isdir(out):
        raise PathgraphError(f"--out {out} is a directory")
    parent = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(parent):
        raise PathgraphError(f"--out: directory {parent} does not exist")
    info = run_demo(out, n_grid=args.n_grid)
    lo, hi = info["slice_at_0.5"]
    print(f"time-optimal duration {info['time_optimal_s']:.4f} s; λ = 0.5: {info['lambda_0.5_s']:.4f} s; "
          f"W(R, 0.5) = [{lo:.4f}, {hi:.4f}] 1/s; largest limit ratio 10x between grid points "
          f"{info['dense_limit_ratio']:.4f}")
    print(f"wrote {out}")
    return EXIT_OK


def _paper_example(args) -> int:
    from .paper import figures, report, run
    if os.path.exists(args.out_dir) and not os.path.isdir(args.out_dir):
        raise PathgraphError(f"--out-dir {args.out_dir} exists and is not a directory")
    example = run(n_grid=args.n_grid)
    print(report(example))
    for path in figures(example, args.out_dir):
        print(f"wrote {path}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pathgraph", description="Kinodynamic path switching for robot manipulators.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    demo = sub.add_parser("demo", help="phase-plane figure of a Panda reach-avoid set and its profiles")
    demo.add_argument("--out", default="pathgraph-demo.png", help="PNG to write (default: %(default)s)")
    demo.add_argument("--n-grid", type=int, default=400, help="grid intervals (default: %(default)s)")
    demo.set_defaults(func=_demo)
    paper = sub.add_parser("paper-example", help="reproduce §4 of the paper: switch, I_A, I_B, I*, Figs. 1-4")
    paper.add_argument("--out-dir", default="paper-figures", help="folder for the four PNGs (default: %(default)s)")
    paper.add_argument("--n-grid", type=int, default=1000, help="grid intervals (default: %(default)s)")
    paper.set_defaults(func=_paper_example)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InfeasibleError as exc:
        sys.stderr.write(f"pathgraph: {exc}\n")
        return EXIT_INFEASIBLE
    except PathgraphError as exc:
        sys.stderr.write(f"pathgraph: {exc}\n")
        return EXIT_INPUT
    except BrokenPipeError:            # output piped into a reader that quit (e.g. head)
        return EXIT_OK
    except KeyboardInterrupt:
        sys.stderr.write("pathgraph: interrupted\n")
        return 130
    except Exception as exc:  # never a traceback on the command line
        sys.stderr.write(f"pathgraph: internal error: {type(exc).__name__}: {exc}\n")
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
