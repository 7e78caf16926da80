"""``python -m cosim.ssp libcosim|fmpy OUT.ssp [--json FILE]``: run an exported SSP package with
either tool and print the final values of every output connector."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cosim.errors import InputError
from cosim.process.exit_guard import install_exit_guard
from cosim.ssp.runners import run_with_fmpy, run_with_libcosim


def _main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cosim.ssp",
                                     description="run an SSP package exported by modalcat")
    parser.add_argument("tool", choices=("libcosim", "fmpy"))
    parser.add_argument("ssp")
    parser.add_argument("--steps", type=int, help="number of steps (default: stop/step of the SSD)")
    parser.add_argument("--fmpy-start", action="store_true",
                        help="libcosim only: zeros on the inputs in step 1, as fmpy does")
    parser.add_argument("--zero-start", action="store_true",
                        help="fmpy only: keep fmpy's zeros on the inputs in step 1")
    parser.add_argument("--json", help="write the series to this JSON file")
    args = parser.parse_args(argv)
    install_exit_guard()
    try:
        if args.tool == "fmpy":
            series = run_with_fmpy(args.ssp, args.steps, zero_start=args.zero_start)
        else:
            series = run_with_libcosim(args.ssp, args.steps, fmpy_start=args.fmpy_start)
    except InputError as exc:           # a package refused before the tool saw it
        print(f"python -m cosim.ssp: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        Path(args.json).write_text(json.dumps(series))
    print(f"{args.tool}: {len(series['t'])} steps to t = {series['t'][-1]:.6g} s")
    for name, values in series.items():
        if name != "t":
            print(f"  {name} = {values[-1]:.12g}")
    return 0



if __name__ == "__main__":
    sys.exit(_main())
