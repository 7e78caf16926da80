"""ModalCatenary.fmu in a non-Python host: a minimal C program (gcc) that dlopens the FMU binary
and runs fmi2Instantiate / SetupExperiment / Enter- and ExitInitializationMode / DoStep for 1 s
with a constant F_1 = 100 N, printing w_1.  It needs only LD_PRELOAD=<libpython> and PYTHONPATH to
the site-packages holding numpy and scipy (docs/fmu_host.md).  Skipped without gcc.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from cosim.fmus.build import build_fmus
from fmu_catenary import CatenaryModel, load_catenary

HOST_C = r"""
/* Minimal FMI 2.0 co-simulation host: no FMI headers, no Python, only dlopen. */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef unsigned int fmi2ValueReference;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef struct {
    void (*logger)(fmi2ComponentEnvironment, const char *, fmi2Status, const char *,
                   const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

static void logger(fmi2ComponentEnvironment env, const char *name, fmi2Status status,
                   const char *category, const char *message, ...) {
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s status %d] ", name, (int)status);
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

#define LOAD(fn) fn##_t fn = (fn##_t)dlsym(lib, #fn); \
    if (!fn) { fprintf(stderr, "missing %s\n", #fn); return 2; }
#define CHECK(call) if ((call) != fmi2OK) { fprintf(stderr, "%s failed\n", #call); return 3; }

typedef fmi2Component (*fmi2Instantiate_t)(const char *, fmi2Type, const char *, const char *,
                                           const fmi2CallbackFunctions *, int, int);
typedef fmi2Status (*fmi2SetupExperiment_t)(fmi2Component, int, double, double, int, double);
typedef fmi2Status (*fmi2EnterInitializationMode_t)(fmi2Component);
typedef fmi2Status (*fmi2ExitInitializationMode_t)(fmi2Component);
typedef fmi2Status (*fmi2SetReal_t)(fmi2Component, const fmi2ValueReference *, size_t,
                                    const double *);
typedef fmi2Status (*fmi2GetReal_t)(fmi2Component, const fmi2ValueReference *, size_t, double *);
typedef fmi2Status (*fmi2SetString_t)(fmi2Component, const fmi2ValueReference *, size_t,
                                      const char *const *);
typedef fmi2Status (*fmi2DoStep_t)(fmi2Component, double, double, int);
typedef fmi2Status (*fmi2Terminate_t)(fmi2Component);
typedef void (*fmi2FreeInstance_t)(fmi2Component);

/* usage: host LIBRARY RESOURCE_URI GUID CATENARY_FILE vr_file vr_fcut vr_x1 vr_F1 vr_w1 */
int main(int argc, char **argv) {
    if (argc != 10) { fprintf(stderr, "usage: see source\n"); return 1; }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2SetReal) LOAD(fmi2GetReal) LOAD(fmi2SetString)
    LOAD(fmi2DoStep) LOAD(fmi2Terminate) LOAD(fmi2FreeInstance)
    fmi2ValueReference vr_file = atoi(argv[5]), vr_fcut = atoi(argv[6]), vr_x1 = atoi(argv[7]),
                       vr_F1 = atoi(argv[8]), vr_w1 = atoi(argv[9]);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("cat", fmi2CoSimulation, argv[3], argv[2], &cb, 0, 1);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 3; }
    const char *file = argv[4];
    double fcut = 20.0, x1 = 90.0, F0 = 0.0, F1 = 100.0, w1 = 0.0, h = 1e-3;
    CHECK(fmi2SetString(c, &vr_file, 1, &file))
    CHECK(fmi2SetReal(c, &vr_fcut, 1, &fcut))
    CHECK(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0))
    CHECK(fmi2EnterInitializationMode(c))
    CHECK(fmi2SetReal(c, &vr_x1, 1, &x1))
    CHECK(fmi2SetReal(c, &vr_F1, 1, &F0))      /* static dead-load start */
    CHECK(fmi2ExitInitializationMode(c))
    for (int i = 0; i < 1000; i++) {           /* 1 s with F_1 = 100 N */
        CHECK(fmi2SetReal(c, &vr_F1, 1, &F1))
        CHECK(fmi2DoStep(c, i * h, h, 1))
    }
    CHECK(fmi2GetReal(c, &vr_w1, 1, &w1))
    printf("w_1 = %.17g\n", w1);
    CHECK(fmi2Terminate(c))
    fmi2FreeInstance(c);
    return 0;
}
"""


def libpython() -> Path:
    """The shared libpython of the running interpreter (what a C host must LD_PRELOAD)."""
    libdir, soname = sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME")
    return Path(libdir) / soname


def host_environment() -> dict[str, str]:
    """The environment docs/fmu_host.md tells a non-Python host to set."""
    site = [p for p in sys.path if p.rstrip("/").endswith("site-packages")]
    return {"LD_PRELOAD": str(libpython()),         # the Py* symbols the FMU binary needs
            "PYTHONHOME": sys.base_prefix,          # where that Python's standard library is
            "PYTHONPATH": os.pathsep.join(site),    # numpy, scipy
            "LANG": "C.UTF-8"}                      # files are read with the locale encoding


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="linux64 binary only")
def test_catenary_fmu_in_a_c_host(tmp_path):
    lib_python = libpython()
    if not sysconfig.get_config_var("Py_ENABLE_SHARED") or not lib_python.is_file():
        pytest.skip(f"no shared libpython ({lib_python}): Python built without --enable-shared")
    exe = tmp_path / "host"
    (tmp_path / "host.c").write_text(HOST_C)
    subprocess.run(["gcc", "-O1", "-Wall", "-o", str(exe), str(tmp_path / "host.c"), "-ldl"],
                   check=True, capture_output=True, text=True)

    fmu = build_fmus(tmp_path / "fmus", ["ModalCatenary"])["ModalCatenary"]
    unzipped = tmp_path / "ModalCatenary"
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unzipped)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    src = Path(load_catenary(None).source)
    cat_file = tmp_path / "three_spans.toml"
    cat_file.write_text(src.read_text().replace("n_spans = 10 ", "n_spans = 3 ", 1))
    assert "n_spans = 3 " in cat_file.read_text()

    env = host_environment()
    env.update(PATH="/usr/bin:/bin", HOME=str(tmp_path))   # nothing of this process leaks in
    args = [str(exe), str(unzipped / "binaries" / "linux64" / "ModalCatenary.so"),
            (unzipped / "resources").as_uri(), md.guid, str(cat_file),
            *(str(vr[n]) for n in ("catenary_file", "f_cutoff_hz", "x_1", "F_1", "w_1"))]
    proc = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)
    assert proc.returncode == 0, (proc.returncode, proc.stdout, proc.stderr[-3000:])
    assert "corrupted" not in proc.stderr and "double free" not in proc.stderr
    w1 = float(proc.stdout.split("w_1 =")[1])

    model = CatenaryModel(load_catenary(cat_file), 20.0, 1)   # the same run, core only
    model.set_static_contact([90.0], [0.0])
    for _ in range(1000):
        model.step(1e-3, [90.0], [100.0])
    want = float(model.contact_height([90.0])[0][0])
    assert w1 == pytest.approx(want, rel=1e-12)
    uplift = w1 - model.static_height(90.0)
    static = float(model.static_response([90.0], [100.0])[0])
    assert 0.2 * static < uplift < 2.0 * static     # it oscillates about the static uplift
