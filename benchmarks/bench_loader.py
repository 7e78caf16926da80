"""Benchmark: the cost of the FMUs' native loader (cosim/fmus/loader.c) per FMI call.

    python benchmarks/bench_loader.py [--repeat 5] [--steps 4000]

The same ModalCatenary.fmu (3-span catenary, modes to 20 Hz) stepped by a plain fmpy loop
(set x_1 = 90 m and a varying F_1, fmi2DoStep, get w_1: three FMI calls per step) two ways, interleaved, best of
--repeat each: through the loader (binaries/linux64/ModalCatenary.so, as built) and through
pythonfmu's binary directly (an unpacked copy whose ModalCatenary_pythonfmu.so takes the
loader's place; this process is a Python host, so that copy runs too). Prints the time per step
of each and the difference per FMI call.
"""
import argparse
import math
import shutil
import sys
import tempfile
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _unpack(fmu: Path, dest: Path, direct: bool) -> Path:
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    if direct:   # pythonfmu's binary where the loader was
        lib = dest / "binaries" / "linux64"
        shutil.move(lib / "ModalCatenary_pythonfmu.so", lib / "ModalCatenary.so")
    return dest


def _run(unpacked: Path, name: str, cat_file: str, steps: int) -> float:
    """Seconds per step of the stepping loop (instantiation and set-up excluded)."""
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(unpacked / "modelDescription.xml"))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=str(unpacked), modelIdentifier="ModalCatenary",
                  instanceName=name)
    s.instantiate(loggingOn=False)
    s.setString([vr["catenary_file"]], [cat_file])
    s.setReal([vr["f_cutoff_hz"]], [20.0])
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    ins, out = [vr["x_1"], vr["F_1"]], [vr["w_1"]]
    h = 1e-3
    t0 = time.perf_counter()
    for i in range(steps):
        s.setReal(ins, [90.0, 100.0 + 20.0 * math.sin(40.0 * i * h)])
        s.doStep(i * h, h)
        s.getReal(out)
    dt = (time.perf_counter() - t0) / steps
    s.terminate()
    s.freeInstance()
    return dt


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--steps", type=int, default=4000)
    args = parser.parse_args()
    from cosim.fmus.build import build_fmus
    from fmu_catenary import load_catenary
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        fmu = build_fmus(tmp / "fmus", ["ModalCatenary"])["ModalCatenary"]
        names = zipfile.ZipFile(fmu).namelist()
        if "binaries/linux64/ModalCatenary_pythonfmu.so" not in names:
            print("built without the loader (no C compiler): nothing to compare")
            return 1
        cat = tmp / "cat3.toml"
        cat.write_text(Path(load_catenary(None).source).read_text()
                       .replace("n_spans = 10 ", "n_spans = 3 ", 1))
        dirs = {"loader": _unpack(fmu, tmp / "loader", False),
                "direct": _unpack(fmu, tmp / "direct", True)}
        best = {k: float("inf") for k in dirs}
        for r in range(args.repeat):                 # interleaved: same machine load
            for key, d in dirs.items():
                best[key] = min(best[key], _run(d, f"{key}{r}", str(cat), args.steps))
    for key, v in best.items():
        print(f"{key:7s}: {v * 1e6:8.2f} us per step (best of {args.repeat} x {args.steps})")
    diff = best["loader"] - best["direct"]
    print(f"loader - direct: {diff * 1e6:+.2f} us per step, {diff / 3 * 1e9:+.0f} ns per FMI call "
          f"({100 * diff / best['direct']:+.2f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
