/* A plain FMI 2.0 co-simulation master in C, as a native tool would be: no FMI headers, no
 * Python, only dlopen.  It loads unpacked FMUs, sets parameters, runs a Jacobi loop (get every
 * connection's source, set its destination, step every FMU from t to t + h) and writes the
 * recorded outputs after every step as CSV.  tests/test_fmus_native_host.py compiles it with the system
 * C compiler and runs it with nothing but PATH, HOME and LANG in its environment.
 *
 * usage: c_host [options]
 *   -f NAME DIR GUID      an FMU unpacked in DIR (model identifier NAME), the next index
 *   -p I T VR VALUE       set a parameter of FMU I before initialisation; T = R|I|B|S
 *   -c I VR J VR          connection (Real): output VR of FMU I -> input VR of FMU J
 *   -u I VR VALUE         hold Real input VR of FMU I at VALUE, set before every step
 *   -o I VR               record Real VR of FMU I after every step
 *   -s STEP -n STEPS      communication step [s] and number of steps
 *   -w OUT.csv            where the recorded series go (t first)
 *   -a I VR               after the loop, the abuse sequence on FMU I with the fixed Real
 *                         parameter VR: set it (FMI 2.0: refused), step with a communication
 *                         point that is not the FMU's time (refused), each status printed
 *   -e I VR               print Integer VR of FMU I at the end (n_errors)
 * Exit status: 0 if every call that should succeed did (then fmi2Terminate and
 * fmi2FreeInstance for all), 3 if one failed (after freeing what was instantiated), 2 for a
 * load error, 1 for bad usage.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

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

typedef struct {
    fmi2Component (*instantiate)(const char *, fmi2Type, const char *, const char *,
                                 const fmi2CallbackFunctions *, int, int);
    fmi2Status (*setup)(fmi2Component, int, double, double, int, double);
    fmi2Status (*enter)(fmi2Component);
    fmi2Status (*exit_init)(fmi2Component);
    fmi2Status (*set_real)(fmi2Component, const fmi2ValueReference *, size_t, const double *);
    fmi2Status (*get_real)(fmi2Component, const fmi2ValueReference *, size_t, double *);
    fmi2Status (*set_integer)(fmi2Component, const fmi2ValueReference *, size_t, const int *);
    fmi2Status (*get_integer)(fmi2Component, const fmi2ValueReference *, size_t, int *);
    fmi2Status (*set_boolean)(fmi2Component, const fmi2ValueReference *, size_t, const int *);
    fmi2Status (*set_string)(fmi2Component, const fmi2ValueReference *, size_t,
                             const char *const *);
    fmi2Status (*do_step)(fmi2Component, double, double, int);
    fmi2Status (*terminate)(fmi2Component);
    void (*free_instance)(fmi2Component);
    fmi2Component c;
    char name[64];
} Fmu;

#define MAX 16
static Fmu fmus[MAX];
static int n_fmus;

static void logger(fmi2ComponentEnvironment env, const char *name, fmi2Status status,
                   const char *category, const char *message, ...) {
    va_list args;
    (void)env;
    (void)category;
    va_start(args, message);
    fprintf(stderr, "[%s status %d] ", name, (int)status);
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static int load(Fmu *f, const char *name, const char *dir, const char *guid) {
    char path[4096], uri[4096];
    static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, name);
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    snprintf(f->name, sizeof f->name, "%s", name);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return -1; }
    struct { void **dst; const char *sym; } syms[] = {
        {(void **)&f->instantiate, "fmi2Instantiate"}, {(void **)&f->setup, "fmi2SetupExperiment"},
        {(void **)&f->enter, "fmi2EnterInitializationMode"},
        {(void **)&f->exit_init, "fmi2ExitInitializationMode"},
        {(void **)&f->set_real, "fmi2SetReal"}, {(void **)&f->get_real, "fmi2GetReal"},
        {(void **)&f->set_integer, "fmi2SetInteger"}, {(void **)&f->get_integer, "fmi2GetInteger"},
        {(void **)&f->set_boolean, "fmi2SetBoolean"}, {(void **)&f->set_string, "fmi2SetString"},
        {(void **)&f->do_step, "fmi2DoStep"}, {(void **)&f->terminate, "fmi2Terminate"},
        {(void **)&f->free_instance, "fmi2FreeInstance"}};
    for (size_t i = 0; i < sizeof syms / sizeof syms[0]; i++)
        if (!(*syms[i].dst = dlsym(lib, syms[i].sym))) {
            fprintf(stderr, "%s lacks %s\n", path, syms[i].sym);
            return -1;
        }
    f->c = f->instantiate(name, fmi2CoSimulation, guid, uri, &cb, 0, 0);
    if (!f->c) { fprintf(stderr, "%s: fmi2Instantiate returned NULL\n", name); return -1; }
    return 0;
}

static int set_value(Fmu *f, char type, fmi2ValueReference vr, const char *text) {
    double r = atof(text);
    int i = atoi(text), b = strcmp(text, "true") == 0 || strcmp(text, "1") == 0;
    switch (type) {
    case 'R': return f->set_real(f->c, &vr, 1, &r);
    case 'I': return f->set_integer(f->c, &vr, 1, &i);
    case 'B': return f->set_boolean(f->c, &vr, 1, &b);
    case 'S': return f->set_string(f->c, &vr, 1, &text);
    }
    return fmi2Error;
}

#define FAIL(...) do { fprintf(stderr, __VA_ARGS__); fputc('\n', stderr); rc = 3; goto done; } while (0)

int main(int argc, char **argv) {
    struct { int from, to; fmi2ValueReference out, in; } links[MAX];
    struct { int fmu; fmi2ValueReference vr; } rec[MAX];
    struct { int fmu; fmi2ValueReference vr; double value; } held[MAX];
    int n_links = 0, n_rec = 0, n_held = 0, abuse = -1, show = -1, rc = 0;
    fmi2ValueReference abuse_vr = 0, show_vr = 0;
    double h = 1e-3;
    long n = 0;
    const char *out = NULL;
    FILE *csv = NULL;
    for (int a = 1; a < argc; a++) {     /* pass 1: load the FMUs */
        if (strcmp(argv[a], "-f") == 0 && a + 3 < argc && n_fmus < MAX) {
            if (load(&fmus[n_fmus], argv[a + 1], argv[a + 2], argv[a + 3]) != 0) {
                rc = 2;
                goto done;
            }
            n_fmus++;
            a += 3;
        }
    }
    for (int a = 1; a < argc; a++) {     /* pass 2: everything else */
        const char *o = argv[a];
        if (strcmp(o, "-f") == 0) a += 3;
        else if (strcmp(o, "-p") == 0 && a + 4 < argc) {
            int i = atoi(argv[a + 1]);
            if (i < 0 || i >= n_fmus) FAIL("-p: no FMU %d", i);
            if (set_value(&fmus[i], argv[a + 2][0], (fmi2ValueReference)atol(argv[a + 3]),
                          argv[a + 4]) != fmi2OK)
                FAIL("setting %s %s = %s failed", fmus[i].name, argv[a + 3], argv[a + 4]);
            a += 4;
        } else if (strcmp(o, "-c") == 0 && a + 4 < argc && n_links < MAX) {
            links[n_links].from = atoi(argv[a + 1]);
            links[n_links].out = (fmi2ValueReference)atol(argv[a + 2]);
            links[n_links].to = atoi(argv[a + 3]);
            links[n_links].in = (fmi2ValueReference)atol(argv[a + 4]);
            if (links[n_links].from >= n_fmus || links[n_links].to >= n_fmus) FAIL("-c: no FMU");
            n_links++;
            a += 4;
        } else if (strcmp(o, "-u") == 0 && a + 3 < argc && n_held < MAX) {
            held[n_held].fmu = atoi(argv[a + 1]);
            held[n_held].vr = (fmi2ValueReference)atol(argv[a + 2]);
            held[n_held].value = atof(argv[a + 3]);
            if (held[n_held].fmu >= n_fmus) FAIL("-u: no FMU");
            n_held++;
            a += 3;
        } else if (strcmp(o, "-o") == 0 && a + 2 < argc && n_rec < MAX) {
            rec[n_rec].fmu = atoi(argv[a + 1]);
            rec[n_rec].vr = (fmi2ValueReference)atol(argv[a + 2]);
            if (rec[n_rec].fmu >= n_fmus) FAIL("-o: no FMU");
            n_rec++;
            a += 2;
        } else if (strcmp(o, "-s") == 0 && a + 1 < argc) h = atof(argv[++a]);
        else if (strcmp(o, "-n") == 0 && a + 1 < argc) n = atol(argv[++a]);
        else if (strcmp(o, "-w") == 0 && a + 1 < argc) out = argv[++a];
        else if (strcmp(o, "-a") == 0 && a + 2 < argc) {
            abuse = atoi(argv[a + 1]);
            abuse_vr = (fmi2ValueReference)atol(argv[a + 2]);
            a += 2;
        } else if (strcmp(o, "-e") == 0 && a + 2 < argc) {
            show = atoi(argv[a + 1]);
            show_vr = (fmi2ValueReference)atol(argv[a + 2]);
            a += 2;
        } else {
            fprintf(stderr, "bad argument %s (usage: see tests/c_host.c)\n", o);
            rc = 1;
            goto done;
        }
    }
    if (abuse >= n_fmus || show >= n_fmus) FAIL("-a/-e: no such FMU");
    for (int i = 0; i < n_fmus; i++) {
        if (fmus[i].setup(fmus[i].c, 0, 0.0, 0.0, 1, n * h) != fmi2OK) FAIL("setup failed");
        if (fmus[i].enter(fmus[i].c) != fmi2OK) FAIL("enter initialization failed");
    }
    for (int i = 0; i < n_fmus; i++)
        if (fmus[i].exit_init(fmus[i].c) != fmi2OK) FAIL("%s: exit initialization failed",
                                                         fmus[i].name);
    if (out && !(csv = fopen(out, "w"))) FAIL("cannot write %s", out);
    for (long k = 0; k < n; k++) {       /* Jacobi: all from the values of t, then all step */
        double v[MAX];
        for (int l = 0; l < n_links; l++)
            if (fmus[links[l].from].get_real(fmus[links[l].from].c, &links[l].out, 1, &v[l]))
                FAIL("get failed at step %ld", k);
        for (int l = 0; l < n_links; l++)
            if (fmus[links[l].to].set_real(fmus[links[l].to].c, &links[l].in, 1, &v[l]))
                FAIL("set failed at step %ld", k);
        for (int u = 0; u < n_held; u++)
            if (fmus[held[u].fmu].set_real(fmus[held[u].fmu].c, &held[u].vr, 1, &held[u].value))
                FAIL("set failed at step %ld", k);
        for (int i = 0; i < n_fmus; i++)
            if (fmus[i].do_step(fmus[i].c, k * h, h, 1) != fmi2OK)
                FAIL("%s: fmi2DoStep failed at step %ld", fmus[i].name, k);
        if (csv) {
            fprintf(csv, "%.17g", (k + 1) * h);
            for (int r = 0; r < n_rec; r++) {
                double y;
                if (fmus[rec[r].fmu].get_real(fmus[rec[r].fmu].c, &rec[r].vr, 1, &y))
                    FAIL("get failed at step %ld", k);
                fprintf(csv, ",%.17g", y);
            }
            fputc('\n', csv);
        }
    }
    if (abuse >= 0) {
        Fmu *f = &fmus[abuse];
        double value = 1.0;
        printf("refused set: status %d\n", (int)f->set_real(f->c, &abuse_vr, 1, &value));
        printf("refused step: status %d\n", (int)f->do_step(f->c, n * h + 1.0, h, 1));
    }
    if (show >= 0) {
        int value = -1;
        if (fmus[show].get_integer(fmus[show].c, &show_vr, 1, &value) != fmi2OK)
            FAIL("get_integer failed");
        printf("integer %u = %d\n", show_vr, value);
    }
done:
    if (csv) fclose(csv);
    for (int i = 0; i < n_fmus; i++) {   /* teardown, also after a failure */
        if (!fmus[i].c) continue;
        fmi2Status s = fmus[i].terminate(fmus[i].c);
        printf("%s: terminate status %d\n", fmus[i].name, (int)s);
        fmus[i].free_instance(fmus[i].c);
    }
    fflush(stdout);
    return rc;
}
