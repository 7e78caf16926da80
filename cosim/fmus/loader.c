/* ModalCat FMU loader: binaries/linux64/<Model>.so of the FMUs that `modalcat build` makes.
 *
 * pythonfmu's binary (kept beside this file as <Model>_pythonfmu.so) runs the model in an
 * embedded CPython but is not linked against libpython: a host that is not itself Python cannot
 * load it ("undefined symbol: _Py_NoneStruct").  This loader, on the first fmi2Instantiate:
 *
 *   1. if the process already runs a Python (a Python host: fmpy, libcosimpy, ...) or has a
 *      libpython loaded, uses it as it is (a preloaded, not yet started libpython with no
 *      PYTHONHOME set gets the settings of step 2 if it is the same library);
 *   2. otherwise reads resources/modalcat_python.txt (written by `modalcat build`: the libpython,
 *      home and module search path of the Python that ran the build), or, when the environment
 *      variable MODALCAT_PYTHON names a Python executable, asks that Python the same questions
 *      (it runs resources/modalcat-python-probe.py), checks that the standard library, numpy
 *      and scipy are there, loads libpython with RTLD_GLOBAL and sets PYTHONHOME and
 *      PYTHONPATH for the interpreter's start only (the host's environment is restored after);
 *   3. checks resources/ (slavemodule.txt and the module it names: pythonfmu crashes
 *      without them) and hands pythonfmu a plain path (it decodes only %20 of a URI);
 *   4. loads <Model>_pythonfmu.so and forwards every fmi2 function to it.
 *
 * On any failure fmi2Instantiate logs one message (what was looked for, how to fix it) and
 * returns NULL.  Each instance gets its own logger relay: a call during which the model logged
 * a refusal (status fmi2Error) and which pythonfmu then answers with fmi2Fatal (it turns every
 * Python exception into fatal) returns fmi2Error instead, pythonfmu's second, generic message
 * is dropped, and the instance can be reset or freed (the model keeps it valid).  pythonfmu
 * drops all messages when logging is off, so the model always logs and the relay applies the
 * host's loggingOn / fmi2SetDebugLogging to the debug messages (errors always pass).
 * Built by `modalcat build` with the system C compiler:
 *   cc -shared -fPIC -O2 -fvisibility=hidden loader.c -ldl -lpthread
 * See docs/fmu_host.md.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <pthread.h>
#include <spawn.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

extern char **environ;

/* ---- FMI 2.0 types (fmi2TypesPlatform.h, fmi2FunctionTypes.h) ---------------------------- */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
#define fmi2True 1
#define fmi2False 0
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated }
    fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))
#define CONFIG_FILE "modalcat_python.txt"
#define PROBE_FILE "modalcat-python-probe.py"
#define ENV_PYTHON "MODALCAT_PYTHON"
#define HELP "docs/fmu_host.md"
#define MSG_MAX 4096

/* ---- the forwarded functions ------------------------------------------------------------- */
#define FMI2_FUNCTIONS(X) \
    X(const char *, fmi2GetTypesPlatform, (void)) \
    X(const char *, fmi2GetVersion, (void)) \
    X(fmi2Status, fmi2SetDebugLogging, (fmi2Component, fmi2Boolean, size_t, const fmi2String[])) \
    X(fmi2Component, fmi2Instantiate, (fmi2String, fmi2Type, fmi2String, fmi2String, \
                                       const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean)) \
    X(void, fmi2FreeInstance, (fmi2Component)) \
    X(fmi2Status, fmi2SetupExperiment, (fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, \
                                        fmi2Boolean, fmi2Real)) \
    X(fmi2Status, fmi2EnterInitializationMode, (fmi2Component)) \
    X(fmi2Status, fmi2ExitInitializationMode, (fmi2Component)) \
    X(fmi2Status, fmi2Terminate, (fmi2Component)) \
    X(fmi2Status, fmi2Reset, (fmi2Component)) \
    X(fmi2Status, fmi2GetReal, (fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[])) \
    X(fmi2Status, fmi2GetInteger, (fmi2Component, const fmi2ValueReference[], size_t, \
                                   fmi2Integer[])) \
    X(fmi2Status, fmi2GetBoolean, (fmi2Component, const fmi2ValueReference[], size_t, \
                                   fmi2Boolean[])) \
    X(fmi2Status, fmi2GetString, (fmi2Component, const fmi2ValueReference[], size_t, \
                                  fmi2String[])) \
    X(fmi2Status, fmi2SetReal, (fmi2Component, const fmi2ValueReference[], size_t, \
                                const fmi2Real[])) \
    X(fmi2Status, fmi2SetInteger, (fmi2Component, const fmi2ValueReference[], size_t, \
                                   const fmi2Integer[])) \
    X(fmi2Status, fmi2SetBoolean, (fmi2Component, const fmi2ValueReference[], size_t, \
                                   const fmi2Boolean[])) \
    X(fmi2Status, fmi2SetString, (fmi2Component, const fmi2ValueReference[], size_t, \
                                  const fmi2String[])) \
    X(fmi2Status, fmi2GetFMUstate, (fmi2Component, fmi2FMUstate *)) \
    X(fmi2Status, fmi2SetFMUstate, (fmi2Component, fmi2FMUstate)) \
    X(fmi2Status, fmi2FreeFMUstate, (fmi2Component, fmi2FMUstate *)) \
    X(fmi2Status, fmi2SerializedFMUstateSize, (fmi2Component, fmi2FMUstate, size_t *)) \
    X(fmi2Status, fmi2SerializeFMUstate, (fmi2Component, fmi2FMUstate, fmi2Byte[], size_t)) \
    X(fmi2Status, fmi2DeSerializeFMUstate, (fmi2Component, const fmi2Byte[], size_t, \
                                            fmi2FMUstate *)) \
    X(fmi2Status, fmi2GetDirectionalDerivative, (fmi2Component, const fmi2ValueReference[], \
        size_t, const fmi2ValueReference[], size_t, const fmi2Real[], fmi2Real[])) \
    X(fmi2Status, fmi2SetRealInputDerivatives, (fmi2Component, const fmi2ValueReference[], \
        size_t, const fmi2Integer[], const fmi2Real[])) \
    X(fmi2Status, fmi2GetRealOutputDerivatives, (fmi2Component, const fmi2ValueReference[], \
        size_t, const fmi2Integer[], fmi2Real[])) \
    X(fmi2Status, fmi2DoStep, (fmi2Component, fmi2Real, fmi2Real, fmi2Boolean)) \
    X(fmi2Status, fmi2CancelStep, (fmi2Component)) \
    X(fmi2Status, fmi2GetStatus, (fmi2Component, const fmi2StatusKind, fmi2Status *)) \
    X(fmi2Status, fmi2GetRealStatus, (fmi2Component, const fmi2StatusKind, fmi2Real *)) \
    X(fmi2Status, fmi2GetIntegerStatus, (fmi2Component, const fmi2StatusKind, fmi2Integer *)) \
    X(fmi2Status, fmi2GetBooleanStatus, (fmi2Component, const fmi2StatusKind, fmi2Boolean *)) \
    X(fmi2Status, fmi2GetStringStatus, (fmi2Component, const fmi2StatusKind, fmi2String *))

#define DECLARE(ret, name, args) typedef ret(*name##_f) args;
FMI2_FUNCTIONS(DECLARE)
#define MEMBER(ret, name, args) name##_f name;
static struct { FMI2_FUNCTIONS(MEMBER) } model;   /* the functions of <Model>_pythonfmu.so */

static pthread_mutex_t load_lock = PTHREAD_MUTEX_INITIALIZER;
static int model_loaded = 0;

/* One instance: the model's component and the host's callbacks; the model logs through
 * `relay`, which sees every message of a call (pythonfmu keeps a pointer to `relay_cb`). */
typedef struct {
    fmi2Component inner;
    fmi2CallbackFunctions host;
    fmi2CallbackFunctions relay_cb;
    int refused;          /* the model logged an error during the current call */
    int logging_on;       /* the host's loggingOn / fmi2SetDebugLogging: messages of status OK */
    size_t n_categories;  /* ... of these categories only (none: all) */
    char categories[8][64];
    char name[128];       /* instance name, for the loader's own messages */
} Instance;

/* ---- small helpers ----------------------------------------------------------------------- */
static int is_file(const char *path) {
    struct stat st;
    return path[0] && stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

static int is_dir(const char *path) {
    struct stat st;
    return path[0] && stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

/* msg with every '%' doubled: hosts treat a logger message as a printf format */
static void escape_percent(const char *msg, char *out, size_t size) {
    size_t j = 0;
    for (size_t i = 0; msg[i] && j + 2 < size; i++) {
        if (msg[i] == '%') out[j++] = '%';
        out[j++] = msg[i];
    }
    out[j] = '\0';
}

static void host_log(const fmi2CallbackFunctions *cb, fmi2String name, fmi2Status status,
                     const char *category, const char *text) {
    char escaped[2 * MSG_MAX];
    if (!cb || !cb->logger) {
        fprintf(stderr, "%s: %s\n", name ? name : "FMU", text);
        return;
    }
    escape_percent(text, escaped, sizeof escaped);
    cb->logger(cb->componentEnvironment, name ? name : "", status, category ? category : "",
               escaped);   /* never a NULL string: hosts print them */
}

/* the folder of this shared object: .../<fmu>/binaries/linux64 */
static int own_dir(char *out, size_t size) {
    Dl_info info;
    char real[PATH_MAX];
    if (!dladdr((void *)&own_dir, &info) || !info.dli_fname) return -1;
    if (!realpath(info.dli_fname, real)) return -1;
    char *slash = strrchr(real, '/');
    if (!slash) return -1;
    *slash = '\0';
    if (snprintf(out, size, "%s", real) >= (int)size) return -1;
    return 0;
}

/* own file name without ".so": the model identifier */
static int own_identifier(char *out, size_t size) {
    Dl_info info;
    if (!dladdr((void *)&own_dir, &info) || !info.dli_fname) return -1;
    const char *base = strrchr(info.dli_fname, '/');
    base = base ? base + 1 : info.dli_fname;
    size_t n = strlen(base);
    if (n > 3 && strcmp(base + n - 3, ".so") == 0) n -= 3;
    if (n + 1 > size) return -1;
    memcpy(out, base, n);
    out[n] = '\0';
    return 0;
}

/* decode a file URI (file:///p, file:/p, file://localhost/p) or a plain path into out */
static int uri_to_path(const char *uri, char *out, size_t size) {
    const char *p = uri;
    if (strncmp(p, "file://localhost/", 17) == 0) p += 16;
    else if (strncmp(p, "file:///", 8) == 0) p += 7;
    else if (strncmp(p, "file:/", 6) == 0) p += 5;
    else if (strncmp(p, "file:", 5) == 0) return -1;
    size_t j = 0;
    for (; *p && j + 1 < size; p++) {
        if (p[0] == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            char *end;
            long v = strtol(hex, &end, 16);
            if (*end || v <= 0) return -1;
            out[j++] = (char)v;
            p += 2;
        } else {
            out[j++] = *p;
        }
    }
    if (*p) return -1;
    while (j > 1 && out[j - 1] == '/') j--;
    out[j] = '\0';
    return 0;
}

/* ---- which Python ------------------------------------------------------------------------ */
typedef struct {
    char source[PATH_MAX + 64];   /* where the settings came from, for messages */
    char executable[PATH_MAX], version[32], libpython[PATH_MAX], home[PATH_MAX];
    char path[8 * PATH_MAX], error[MSG_MAX];
} PythonConfig;

/* fill cfg from "key=value" lines; unknown keys and '#' lines are ignored */
static void parse_config(char *text, PythonConfig *cfg) {
    for (char *line = strtok(text, "\n"); line; line = strtok(NULL, "\n")) {
        char *eq = strchr(line, '=');
        if (line[0] == '#' || !eq) continue;
        *eq = '\0';
        const char *key = line, *value = eq + 1;
        struct { const char *key; char *dst; size_t size; } fields[] = {
            {"executable", cfg->executable, sizeof cfg->executable},
            {"version", cfg->version, sizeof cfg->version},
            {"libpython", cfg->libpython, sizeof cfg->libpython},
            {"home", cfg->home, sizeof cfg->home},
            {"path", cfg->path, sizeof cfg->path},
            {"error", cfg->error, sizeof cfg->error}};
        for (size_t i = 0; i < sizeof fields / sizeof fields[0]; i++)
            if (strcmp(key, fields[i].key) == 0) snprintf(fields[i].dst, fields[i].size, "%s", value);
    }
}

static int read_config_file(const char *file, PythonConfig *cfg, char *err, size_t errsize) {
    FILE *fh = fopen(file, "r");
    if (!fh) {
        snprintf(err, errsize, "cannot read %s (%s): the FMU is incomplete; unpack it again "
                 "or rebuild it with `modalcat build`, or set %s to a python executable "
                 "with numpy and scipy (%s)", file, strerror(errno), ENV_PYTHON, HELP);
        return -1;
    }
    static char text[16 * PATH_MAX];
    size_t n = fread(text, 1, sizeof text - 1, fh);
    fclose(fh);
    text[n] = '\0';
    snprintf(cfg->source, sizeof cfg->source, "%s", file);
    parse_config(text, cfg);
    return 0;
}

/* run `python probe.py` and parse what it prints */
static int probe_python(const char *python, const char *probe, PythonConfig *cfg, char *err,
                        size_t errsize) {
    int fds[2];
    pid_t pid;
    char *argv[] = {(char *)python, (char *)probe, NULL};
    posix_spawn_file_actions_t actions;
    snprintf(cfg->source, sizeof cfg->source, "%s=%s", ENV_PYTHON, python);
    if (!is_file(python) || access(python, X_OK) != 0) {
        snprintf(err, errsize, "%s=%s: no such executable file; set it to a python executable "
                 "with numpy and scipy, e.g. /path/to/venv/bin/python, or unset it to use the "
                 "Python recorded at build time (%s)", ENV_PYTHON, python, HELP);
        return -1;
    }
    if (pipe(fds) != 0) {
        snprintf(err, errsize, "cannot run %s: pipe: %s", python, strerror(errno));
        return -1;
    }
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, fds[1], 1);
    posix_spawn_file_actions_addclose(&actions, fds[0]);
    int rc = posix_spawn(&pid, python, &actions, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&actions);
    close(fds[1]);
    if (rc != 0) {
        close(fds[0]);
        snprintf(err, errsize, "%s=%s: cannot run it (%s) (%s)", ENV_PYTHON, python,
                 strerror(rc), HELP);
        return -1;
    }
    static char text[16 * PATH_MAX];
    size_t n = 0;
    ssize_t got;
    while ((got = read(fds[0], text + n, sizeof text - 1 - n)) > 0 ||
           (got < 0 && errno == EINTR))
        if (got > 0) n += (size_t)got;
    close(fds[0]);
    text[n] = '\0';
    int status = 0;
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {}
    parse_config(text, cfg);
    if (!cfg->error[0] && (!WIFEXITED(status) || WEXITSTATUS(status) != 0 || !cfg->libpython[0]))
        snprintf(cfg->error, sizeof cfg->error, "running `%s %s` failed (exit status %d): is "
                 "it a CPython 3 executable?", python, probe,
                 WIFEXITED(status) ? WEXITSTATUS(status) : -1);
    return 0;
}

/* NULL if `package` is a folder of one of the ':'-separated entries of path, else its name */
static int has_package(const char *path, const char *package) {
    char copy[8 * PATH_MAX], file[PATH_MAX + 64];
    snprintf(copy, sizeof copy, "%s", path);
    for (char *save = NULL, *dir = strtok_r(copy, ":", &save); dir;
         dir = strtok_r(NULL, ":", &save)) {
        snprintf(file, sizeof file, "%s/%s/__init__.py", dir, package);
        if (is_file(file)) return 1;
    }
    return 0;
}

/* check cfg: the error it carries, libpython, the standard library, numpy and scipy */
static int check_config(const PythonConfig *cfg, char *err, size_t errsize) {
    char file[PATH_MAX + 64];
    const char *fix = "set " ENV_PYTHON " to a python executable (3.11 or newer, with a "
                      "shared libpython) that has numpy and scipy (" HELP ")";
    if (cfg->error[0]) {
        snprintf(err, errsize, "%s: %s; %s", cfg->source, cfg->error, fix);
        return -1;
    }
    if (!is_file(cfg->libpython)) {
        snprintf(err, errsize, "the Python of %s is gone: no libpython at %s; %s", cfg->source,
                 cfg->libpython[0] ? cfg->libpython : "(none named)", fix);
        return -1;
    }
    snprintf(file, sizeof file, "%s/lib/python%s/os.py", cfg->home, cfg->version);
    if (!is_file(file)) {
        snprintf(err, errsize, "the Python of %s has no standard library at %s; %s",
                 cfg->source, file, fix);
        return -1;
    }
    for (int i = 0; i < 2; i++) {
        const char *package = i == 0 ? "numpy" : "scipy";
        if (!has_package(cfg->path, package)) {
            snprintf(err, errsize, "the Python of %s has no %s in its search path %s; install "
                     "numpy and scipy there, or %s", cfg->source, package, cfg->path, fix);
            return -1;
        }
    }
    return 0;
}

/* ---- loading ----------------------------------------------------------------------------- */
static void *python_symbol(const char *name) { return dlsym(RTLD_DEFAULT, name); }

/* Make a libpython available (unless the process has one) and load <Model>_pythonfmu.so.
 * Sets *env_cfg when the interpreter still has to start with that Python's settings. */
static int our_python = 0;   /* the interpreter is to start with the settings of `cfg` */

/* the Python to use: the one MODALCAT_PYTHON names, else the recorded one, checked */
static int choose_python(const char *resources, PythonConfig *cfg, char *err, size_t errsize) {
    const char *python = getenv(ENV_PYTHON);
    char file[PATH_MAX + 64];
    memset(cfg, 0, sizeof *cfg);
    if (python && python[0]) {
        snprintf(file, sizeof file, "%s/%s", resources, PROBE_FILE);
        if (probe_python(python, file, cfg, err, errsize) != 0) return -1;
    } else {
        snprintf(file, sizeof file, "%s/%s", resources, CONFIG_FILE);
        if (read_config_file(file, cfg, err, errsize) != 0) return -1;
    }
    return check_config(cfg, err, errsize);
}

/* Make a libpython available (unless the process has one) and load <Model>_pythonfmu.so.
 * Sets *start_env when the interpreter, not started yet, is to start with cfg's settings. */
static int load_model(const char *dir, const char *resources, PythonConfig *cfg, int *start_env,
                      char *err, size_t errsize) {
    int (*is_init)(void) = (int (*)(void))python_symbol("Py_IsInitialized");
    if (!is_init) {                                /* no Python in the process: bring one */
        if (choose_python(resources, cfg, err, errsize) != 0) return -1;
        if (!dlopen(cfg->libpython, RTLD_NOW | RTLD_GLOBAL)) {
            snprintf(err, errsize, "cannot load %s (named by %s): %s; set %s to a python "
                     "executable with numpy and scipy (%s)", cfg->libpython, cfg->source,
                     dlerror(), ENV_PYTHON, HELP);
            return -1;
        }
        our_python = 1;
    } else if (!our_python && !is_init() && !getenv("PYTHONHOME")) {
        /* a libpython preloaded by the host, not started, no PYTHONHOME: if it is the one
         * this FMU would use, start it with that one's settings; else leave it to the host */
        Dl_info info;
        char loaded[PATH_MAX], wanted[PATH_MAX];
        char ignored[MSG_MAX];
        if (choose_python(resources, cfg, ignored, sizeof ignored) == 0 &&
            dladdr((void *)is_init, &info) && info.dli_fname &&
            realpath(info.dli_fname, loaded) && realpath(cfg->libpython, wanted) &&
            strcmp(loaded, wanted) == 0)
            our_python = 1;
    }
    *start_env = our_python;
    if (model_loaded) return 0;
    char id[256], file[PATH_MAX + 300];
    if (own_identifier(id, sizeof id) != 0) {
        snprintf(err, errsize, "cannot find the file name of the FMU binary (dladdr)");
        return -1;
    }
    snprintf(file, sizeof file, "%s/%s_pythonfmu.so", dir, id);
    /* pin this loader: pythonfmu keeps pointers to `relay` in instances a host may leak */
    Dl_info self;
    if (dladdr((void *)&own_dir, &self) && self.dli_fname)
        dlopen(self.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
    void *lib = dlopen(file, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        snprintf(err, errsize, "cannot load the model binary %s: %s; the FMU is incomplete: "
                 "unpack it again or rebuild it with `modalcat build`", file, dlerror());
        return -1;
    }
#define RESOLVE(ret, name, args) \
    if (!(model.name = (name##_f)dlsym(lib, #name))) { \
        snprintf(err, errsize, "the model binary %s lacks %s: rebuild the FMU", file, #name); \
        return -1; }
    FMI2_FUNCTIONS(RESOLVE)
    model_loaded = 1;
    return 0;
}

/* resources/ folder for pythonfmu (a plain path: it decodes only %20 of a URI) and a check
 * that it holds slavemodule.txt and the module named there */
static int check_resources(const char *resources, char *err, size_t errsize) {
    char file[PATH_MAX + 64], module[256] = "";
    if (!is_dir(resources)) {
        snprintf(err, errsize, "resources folder %s not found: unpack the whole FMU", resources);
        return -1;
    }
    snprintf(file, sizeof file, "%s/slavemodule.txt", resources);
    FILE *fh = fopen(file, "r");
    if (!fh || !fgets(module, sizeof module, fh)) {
        if (fh) fclose(fh);
        snprintf(err, errsize, "%s missing or empty: the FMU's resources are damaged; unpack "
                 "it again or rebuild it with `modalcat build`", file);
        return -1;
    }
    fclose(fh);
    module[strcspn(module, "\r\n")] = '\0';
    snprintf(file, sizeof file, "%s/%s.py", resources, module);
    if (!module[0] || strchr(module, '/') || !is_file(file)) {
        snprintf(err, errsize, "slave module %s (named in %s/slavemodule.txt) not found: the "
                 "FMU's resources are damaged; unpack it again or rebuild it with `modalcat "
                 "build`", file, resources);
        return -1;
    }
    return 0;
}

static void relay(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                  fmi2String category, fmi2String message, ...) {
    Instance *inst = (Instance *)env;
    char text[MSG_MAX];
    /* pythonfmu passes the message as the format with no arguments, and the model escapes
     * '%' as "%%": undo that by hand (a lone '%' stays literal; no vsnprintf on text that
     * may hold a conversion without its argument) */
    size_t j = 0;
    for (const char *p = message ? message : ""; *p && j + 1 < sizeof text; p++) {
        text[j++] = *p;
        if (p[0] == '%' && p[1] == '%') p++;
    }
    text[j] = '\0';
    if (status == fmi2Error) inst->refused = 1;
    else if (status == fmi2Fatal && inst->refused &&
             strncmp(text, "Fatal py exception", 18) == 0)
        return;   /* pythonfmu's generic follow-up of the refusal just logged */
    if (status == fmi2OK || status == fmi2Pending) {   /* debug messages: as the host asked */
        if (!inst->logging_on) return;
        int wanted = inst->n_categories == 0;
        for (size_t i = 0; i < inst->n_categories && !wanted; i++)
            wanted = category && strcmp(category, inst->categories[i]) == 0;
        if (!wanted) return;
    }
    host_log(&inst->host, name, status, category, text);
}

/* swap PYTHONHOME / PYTHONPATH in (set = 1) or back out (set = 0) around the first start */
static void swap_env(const PythonConfig *cfg, int set) {
    static const char *names[] = {"PYTHONHOME", "PYTHONPATH"};
    static char *saved[2];
    static int had[2];
    for (int i = 0; i < 2; i++) {
        if (set) {
            const char *old = getenv(names[i]);
            had[i] = old != NULL;
            saved[i] = old ? strdup(old) : NULL;
            setenv(names[i], i == 0 ? cfg->home : cfg->path, 1);
        } else {
            if (had[i] && saved[i]) setenv(names[i], saved[i], 1);
            else unsetenv(names[i]);
            free(saved[i]);
            saved[i] = NULL;
        }
    }
}

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                                     fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                     const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
    static PythonConfig cfg;
    char err[MSG_MAX] = "", dir[PATH_MAX], resources[PATH_MAX], given[PATH_MAX];
    const char *fmu = "FMU";
    Instance *inst = NULL;
    int start_env = 0;
    if (!functions || !functions->logger) return NULL;
    pthread_mutex_lock(&load_lock);
    if (own_dir(dir, sizeof dir) != 0) {
        snprintf(err, sizeof err, "cannot find the FMU binary's own path (dladdr)");
        goto fail;
    }
    /* the FMU's own resources, beside binaries/ (the host's URI may point elsewhere) */
    snprintf(resources, sizeof resources, "%s/../../resources", dir);
    if (!realpath(resources, given)) snprintf(given, sizeof given, "%s", resources);
    snprintf(resources, sizeof resources, "%s", given);
    if (fmuResourceLocation && fmuResourceLocation[0] &&
        uri_to_path(fmuResourceLocation, given, sizeof given) == 0 && is_dir(given))
        snprintf(resources, sizeof resources, "%s", given);
    if (check_resources(resources, err, sizeof err) != 0) goto fail;
    if (strstr(resources, "%20")) {
        snprintf(err, sizeof err, "the FMU is unpacked under %s, whose name holds \"%%20\", "
                 "which its model binary cannot read: unpack it elsewhere", resources);
        goto fail;
    }
    if (load_model(dir, resources, &cfg, &start_env, err, sizeof err) != 0) goto fail;
    inst = calloc(1, sizeof *inst);
    if (!inst) { snprintf(err, sizeof err, "out of memory"); goto fail; }
    inst->host = *functions;
    inst->relay_cb = *functions;
    inst->relay_cb.logger = relay;
    inst->relay_cb.stepFinished = NULL;
    inst->relay_cb.componentEnvironment = inst;
    inst->logging_on = loggingOn != 0;
    snprintf(inst->name, sizeof inst->name, "%s", instanceName ? instanceName : "");
    {
        /* pythonfmu takes the folder from a "file://" prefix and decodes only %20 */
        char uri[PATH_MAX + 16];
        snprintf(uri, sizeof uri, "file://%s", resources);
        int py_started = 0;
        int (*is_init)(void) = (int (*)(void))python_symbol("Py_IsInitialized");
        if (is_init) py_started = is_init();
        if (start_env && !py_started) swap_env(&cfg, 1);
        /* pythonfmu drops every message, errors too, when logging is off: the relay filters */
        inst->inner = model.fmi2Instantiate(instanceName, fmuType, fmuGUID, uri,
                                            &inst->relay_cb, visible, fmi2True);
        if (start_env && !py_started) swap_env(&cfg, 0);
    }
    pthread_mutex_unlock(&load_lock);
    if (!inst->inner) { free(inst); return NULL; }   /* the model logged why */
    return inst;
fail:
    pthread_mutex_unlock(&load_lock);
    free(inst);
    {
        char text[MSG_MAX + 64];
        snprintf(text, sizeof text, "fmi2Instantiate: %s", err);
        host_log(functions, instanceName ? instanceName : fmu, fmi2Error, "logStatusError", text);
    }
    return NULL;
}

/* ---- forwarding -------------------------------------------------------------------------- */
/* a refusal the model logged and pythonfmu answered with fmi2Fatal: the instance is intact */
static fmi2Status answer(Instance *inst, fmi2Status status) {
    return (status == fmi2Fatal && inst->refused) ? fmi2Error : status;
}

#define INST Instance *inst = (Instance *)c; if (!inst) return fmi2Error; inst->refused = 0;
#define FORWARD(call) return answer(inst, call)

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (!inst) return;
    model.fmi2FreeInstance(inst->inner);
    free(inst);
}

/* the model keeps logging everything (see fmi2Instantiate); the relay applies the host's choice */
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                      const fmi2String categories[]) {
    Instance *inst = (Instance *)c;
    if (!inst) return fmi2Error;
    if (n > sizeof inst->categories / sizeof inst->categories[0] || (n && !categories)) {
        host_log(&inst->host, inst->name, fmi2Error, "logStatusError",
                 "fmi2SetDebugLogging: at most 8 categories, and not NULL");
        return fmi2Error;
    }
    inst->logging_on = on != 0;
    inst->n_categories = on ? n : 0;
    for (size_t i = 0; i < inst->n_categories; i++)
        snprintf(inst->categories[i], sizeof inst->categories[i], "%s",
                 categories[i] ? categories[i] : "");
    return fmi2OK;
}
EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                                      fmi2Real tolerance, fmi2Real startTime,
                                      fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    INST FORWARD(model.fmi2SetupExperiment(inst->inner, toleranceDefined, tolerance, startTime,
                                           stopTimeDefined, stopTime));
}
EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    INST FORWARD(model.fmi2EnterInitializationMode(inst->inner));
}
EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    INST FORWARD(model.fmi2ExitInitializationMode(inst->inner));
}
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { INST FORWARD(model.fmi2Terminate(inst->inner)); }
EXPORT fmi2Status fmi2Reset(fmi2Component c) { INST FORWARD(model.fmi2Reset(inst->inner)); }

#define GETSET(name, T) \
    EXPORT fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, T v[]) { \
        INST FORWARD(model.name(inst->inner, vr, n, v)); }
GETSET(fmi2GetReal, fmi2Real)
GETSET(fmi2GetInteger, fmi2Integer)
GETSET(fmi2GetBoolean, fmi2Boolean)
GETSET(fmi2GetString, fmi2String)
GETSET(fmi2SetReal, const fmi2Real)
GETSET(fmi2SetInteger, const fmi2Integer)
GETSET(fmi2SetBoolean, const fmi2Boolean)
GETSET(fmi2SetString, const fmi2String)

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    INST FORWARD(model.fmi2GetFMUstate(inst->inner, s));
}
EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    INST FORWARD(model.fmi2SetFMUstate(inst->inner, s));
}
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    INST FORWARD(model.fmi2FreeFMUstate(inst->inner, s));
}
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    INST FORWARD(model.fmi2SerializedFMUstateSize(inst->inner, s, size));
}
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[],
                                        size_t size) {
    INST FORWARD(model.fmi2SerializeFMUstate(inst->inner, s, bytes, size));
}
EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                          fmi2FMUstate *s) {
    INST FORWARD(model.fmi2DeSerializeFMUstate(inst->inner, bytes, size, s));
}
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                               size_t nu, const fmi2ValueReference z[],
                                               size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    INST FORWARD(model.fmi2GetDirectionalDerivative(inst->inner, u, nu, z, nz, dv, dz));
}
EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                              size_t n, const fmi2Integer order[],
                                              const fmi2Real value[]) {
    INST FORWARD(model.fmi2SetRealInputDerivatives(inst->inner, vr, n, order, value));
}
EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                               size_t n, const fmi2Integer order[],
                                               fmi2Real value[]) {
    INST FORWARD(model.fmi2GetRealOutputDerivatives(inst->inner, vr, n, order, value));
}
EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior) {
    INST FORWARD(model.fmi2DoStep(inst->inner, t, h, noPrior));
}
EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { INST FORWARD(model.fmi2CancelStep(inst->inner)); }

#define STATUS(name, T) \
    EXPORT fmi2Status name(fmi2Component c, const fmi2StatusKind kind, T *value) { \
        INST FORWARD(model.name(inst->inner, kind, value)); }
STATUS(fmi2GetStatus, fmi2Status)
STATUS(fmi2GetRealStatus, fmi2Real)
STATUS(fmi2GetIntegerStatus, fmi2Integer)
STATUS(fmi2GetBooleanStatus, fmi2Boolean)
STATUS(fmi2GetStringStatus, fmi2String)
