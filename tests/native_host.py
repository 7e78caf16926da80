"""Drive tests/c_host.c, the plain C master, from the tests: compile it, unpack FMUs, turn
variable names into its value-reference arguments, run it in an environment of only
PATH=/usr/bin:/bin, HOME and LANG (as a desktop tool is started), and read its CSV."""
from __future__ import annotations

import os
import subprocess
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SOURCE = Path(__file__).with_name("c_host.c")
TYPES = {"Real": "R", "Integer": "I", "Boolean": "B", "String": "S", "Enumeration": "I"}


def compile_host(cc: str, out: Path) -> Path:
    """Compile tests/c_host.c with the C compiler cc into out."""
    subprocess.run([cc, "-O2", "-Wall", "-o", str(out), str(SOURCE), "-ldl"], check=True,
                   capture_output=True, text=True)
    return out


def bare_env(home: str | os.PathLike, **extra: str) -> dict[str, str]:
    """The environment of a tool started from a desktop: nothing of this process leaks in."""
    return {"PATH": "/usr/bin:/bin", "HOME": str(home), "LANG": "C.UTF-8", **extra}


@dataclass
class HostRun:
    """The arguments of one c_host run, built by variable name."""
    exe: Path
    fmus: list[tuple[str, Path, str]] = field(default_factory=list)   # (name, dir, guid)
    vrs: list[dict] = field(default_factory=list)                      # name -> (type, vr)
    args: list[str] = field(default_factory=list)

    def add_fmu(self, fmu: Path, unpack_dir: Path) -> int:
        """Unpack fmu into unpack_dir and add it; return its index."""
        from fmpy import read_model_description
        with zipfile.ZipFile(fmu) as z:
            z.extractall(unpack_dir)
        md = read_model_description(str(fmu))
        self.fmus.append((md.coSimulation.modelIdentifier, unpack_dir, md.guid))
        self.vrs.append({v.name: (TYPES[v.type], v.valueReference) for v in md.modelVariables})
        return len(self.fmus) - 1

    def vr(self, i: int, name: str) -> str:
        return str(self.vrs[i][name][1])

    def param(self, i: int, name: str, value) -> None:
        t = self.vrs[i][name][0]
        text = ("true" if value else "false") if t == "B" else str(value)
        self.args += ["-p", str(i), t, self.vr(i, name), text]

    def connect(self, i: int, out: str, j: int, inp: str) -> None:
        self.args += ["-c", str(i), self.vr(i, out), str(j), self.vr(j, inp)]

    def hold(self, i: int, name: str, value: float) -> None:
        self.args += ["-u", str(i), self.vr(i, name), repr(float(value))]

    def record(self, i: int, name: str) -> None:
        self.args += ["-o", str(i), self.vr(i, name)]

    def command(self, step: float, n: int, csv: Path | None = None) -> list[str]:
        cmd = [str(self.exe)]
        for name, d, guid in self.fmus:
            cmd += ["-f", name, str(d), guid]
        cmd += self.args + ["-s", repr(step), "-n", str(n)]
        return cmd + (["-w", str(csv)] if csv is not None else [])

    def run(self, step: float, n: int, env: dict, csv: Path | None = None, *extra: str,
            timeout: float = 900) -> subprocess.CompletedProcess:
        return subprocess.run(self.command(step, n, csv) + list(extra), env=env,
                              capture_output=True, text=True, timeout=timeout,
                              cwd=env.get("HOME"))


def read_csv(path: Path) -> np.ndarray:
    """The recorded series: one row per step, t first."""
    return np.atleast_2d(np.loadtxt(path, delimiter=","))
