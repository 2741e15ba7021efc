"""Reproduce §4 of the paper: python examples/paper_example.py [OUT_DIR]  (also: pathgraph paper-example)."""

import sys

from pathgraph.faces.paper import figures, report, run

if __name__ == "__main__":
    out_dir = sys.argv[1] if len(sys.argv) > 1 else "paper-figures"
    example = run()
    print(report(example))
    for path in figures(example, out_dir):
        print("wrote", path)
