/*
 * fmi2_loader.c: binaries/linux64/<Model>.so of the linkdamp FMUs.
 *
 * A plain C library (libc, libdl, libpthread only; no Python symbol): it
 * loads into any FMI 2.0 host, with or without Python. It exports every FMI
 * 2.0 co-simulation function and forwards each call to the Python bridge
 * (pyfmi2_bridge.c, shipped beside it as linkdamp_pybridge.so, its functions
 * prefixed linkdamp_py_), which it loads at the first fmi2Instantiate:
 *
 *  - If the process already runs a Python interpreter (fmpy, libcosimpy, a
 *    host embedding Python), the bridge uses it.
 *  - Otherwise it loads a libpython and starts the interpreter once: the one
 *    named by the environment variable LINKDAMP_FMU_PYTHON (a python
 *    executable or a virtual environment's folder; the loader asks that
 *    python where its libpython, prefix and site-packages are), else the one
 *    recorded at build time in resources/linkdamp_python.txt (written by
 *    build/build.py). The interpreter gets that Python's home, only that
 *    environment's site-packages, and ignores PYTHON* variables of the host;
 *    its GIL is released, so that the bridge can take it from any thread.
 *
 * Every failure (libpython not found, wrong version, Python home incomplete,
 * wrong GUID) is a message through the logger and NULL from fmi2Instantiate;
 * nothing here aborts or exits the host. Like the bridge, this library has
 * no exit-time code (no destructor, no atexit handler) and never finalizes
 * the interpreter (build/export/README.md).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>
#include <wchar.h>

#include "fmi2Functions.h"

extern char **environ;

#define ENV_VAR "LINKDAMP_FMU_PYTHON"
#define RECORD_FILE "linkdamp_python.txt"
#define BRIDGE_FILE "linkdamp_pybridge.so"
#define GUID_FILE "modelGUID.txt"

/* PYTHON_QUERY: the program a python is asked with (`python -I -c`); it prints
   key=value lines, the same that build/build.py records. Defined in
   build/native.py, which writes it into the generated header. */
#include "linkdamp_generated.h"

/* ------------------------------------------------------------------------ */
/* Growing strings and messages (never truncated)                            */
/* ------------------------------------------------------------------------ */

static char *vformat(const char *fmt, va_list ap)
{
    va_list aq;
    int n;
    char *s;
    va_copy(aq, ap);
    n = vsnprintf(NULL, 0, fmt, aq);
    va_end(aq);
    if (n < 0) return NULL;
    s = (char *)malloc((size_t)n + 1);
    if (s != NULL) vsnprintf(s, (size_t)n + 1, fmt, ap);
    return s;
}

static char *format(const char *fmt, ...)
{
    va_list ap;
    char *s;
    va_start(ap, fmt);
    s = vformat(fmt, ap);
    va_end(ap);
    return s;
}

static char *copy_string(const char *s)
{
    size_t n = strlen(s != NULL ? s : "");
    char *d = (char *)malloc(n + 1);
    if (d != NULL) memcpy(d, s != NULL ? s : "", n + 1);
    return d;
}

/* Log text through the importer's logger: '%' doubled, no format arguments. */
static void log_text(const fmi2CallbackFunctions *cb, const char *instance, fmi2Status status, const char *text)
{
    size_t n = 0;
    const char *p;
    char *escaped, *q;
    const char *category = status >= fmi2Fatal ? "logStatusFatal" : status >= fmi2Error ? "logStatusError"
                                                                                         : "logStatusWarning";
    if (cb == NULL || cb->logger == NULL || text == NULL) return;
    for (p = text; *p != '\0'; p++) n += (*p == '%') ? 2 : 1;
    escaped = (char *)malloc(n + 1);
    if (escaped == NULL) return;
    for (p = text, q = escaped; *p != '\0'; p++) {
        *q++ = *p;
        if (*p == '%') *q++ = '%';
    }
    *q = '\0';
    cb->logger(cb->componentEnvironment, instance != NULL ? instance : "", status, category, escaped);
    free(escaped);
}

/* ------------------------------------------------------------------------ */
/* Which Python                                                              */
/* ------------------------------------------------------------------------ */

typedef struct {
    char *source;     /* where the description came from, for messages */
    char *version;    /* "3.11" */
    char *libpython;  /* absolute path of the shared library */
    char *home;       /* sys.base_prefix */
    char *stdlib;     /* .../lib/python3.11 */
    char *executable; /* for messages */
    char *sites;      /* site-packages folders, '\n' separated */
} PythonInfo;

static void free_info(PythonInfo *p)
{
    free(p->source);
    free(p->version);
    free(p->libpython);
    free(p->home);
    free(p->stdlib);
    free(p->executable);
    free(p->sites);
    memset(p, 0, sizeof *p);
}

/* Parse "key=value" lines into p (site= lines accumulate). */
static void parse_info(PythonInfo *p, const char *text)
{
    const char *line = text;
    while (line != NULL && *line != '\0') {
        const char *end = strchr(line, '\n');
        size_t n = end != NULL ? (size_t)(end - line) : strlen(line);
        const char *eq = memchr(line, '=', n);
        if (n > 0 && line[n - 1] == '\r') n--;
        if (eq != NULL && line[0] != '#') {
            size_t k = (size_t)(eq - line);
            char *value = (char *)malloc(n - k);
            if (value != NULL) {
                char **slot = NULL;
                memcpy(value, eq + 1, n - k - 1);
                value[n - k - 1] = '\0';
                if (k == 7 && strncmp(line, "version", k) == 0) slot = &p->version;
                else if (k == 9 && strncmp(line, "libpython", k) == 0) slot = &p->libpython;
                else if (k == 4 && strncmp(line, "home", k) == 0) slot = &p->home;
                else if (k == 6 && strncmp(line, "stdlib", k) == 0) slot = &p->stdlib;
                else if (k == 10 && strncmp(line, "executable", k) == 0) slot = &p->executable;
                if (slot != NULL) {
                    free(*slot);
                    *slot = value;
                } else if (k == 4 && strncmp(line, "site", k) == 0) {
                    char *joined = p->sites == NULL ? copy_string(value) : format("%s\n%s", p->sites, value);
                    free(p->sites);
                    free(value);
                    p->sites = joined;
                } else {
                    free(value);
                }
            }
        }
        line = end != NULL ? end + 1 : NULL;
    }
}

static char *read_file(const char *path, size_t limit)
{
    FILE *f = fopen(path, "rb");
    char *buf;
    size_t n = 0, cap = 4096;
    if (f == NULL) return NULL;
    buf = (char *)malloc(cap + 1);
    while (buf != NULL) {
        size_t got = fread(buf + n, 1, cap - n, f);
        n += got;
        if (got == 0 || n >= limit) break;
        if (n == cap) {
            char *bigger = (char *)realloc(buf, 2 * cap + 1);
            if (bigger == NULL) {
                free(buf);
                buf = NULL;
                break;
            }
            buf = bigger;
            cap *= 2;
        }
    }
    fclose(f);
    if (buf != NULL) buf[n] = '\0';
    return buf;
}

static int is_dir(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

static int is_file(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

/* Run `python -I -c PYTHON_QUERY` (python: an executable or a venv folder). */
static int ask_python(const char *given, PythonInfo *p, char **error)
{
    char *exe = NULL;
    int out[2];
    pid_t pid;
    int status = 0, rc;
    char *text = NULL;
    size_t n = 0, cap = 0;
    posix_spawn_file_actions_t actions;
    char *argv[5];
    char *empty_env[] = {NULL};

    if (is_dir(given)) {
        const char *names[] = {"bin/python3", "bin/python"};
        size_t i;
        for (i = 0; i < 2 && exe == NULL; i++) {
            char *candidate = format("%s/%s", given, names[i]);
            if (candidate != NULL && access(candidate, X_OK) == 0) exe = candidate;
            else free(candidate);
        }
        if (exe == NULL) {
            *error = format("%s=%s is a folder without bin/python3 or bin/python (expected a python executable "
                            "or a virtual environment)", ENV_VAR, given);
            return 0;
        }
    } else if (access(given, X_OK) == 0) {
        exe = copy_string(given);
    } else {
        *error = format("%s=%s is neither an executable python nor a virtual environment folder (%s)", ENV_VAR,
                        given, strerror(errno));
        return 0;
    }
    if (pipe(out) != 0) {
        *error = format("%s=%s: cannot create a pipe to ask it (%s)", ENV_VAR, given, strerror(errno));
        free(exe);
        return 0;
    }
    argv[0] = exe;
    argv[1] = (char *)"-I";
    argv[2] = (char *)"-c";
    argv[3] = (char *)PYTHON_QUERY;
    argv[4] = NULL;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, out[1], 1);
    posix_spawn_file_actions_addclose(&actions, out[0]);
    posix_spawn_file_actions_addclose(&actions, out[1]);
    rc = posix_spawn(&pid, exe, &actions, NULL, argv, empty_env);
    posix_spawn_file_actions_destroy(&actions);
    close(out[1]);
    if (rc != 0) {
        close(out[0]);
        *error = format("%s=%s: cannot run %s (%s)", ENV_VAR, given, exe, strerror(rc));
        free(exe);
        return 0;
    }
    for (;;) {
        ssize_t got;
        if (n + 1024 > cap) {
            char *bigger = (char *)realloc(text, cap + 8192);
            if (bigger == NULL) break;
            text = bigger;
            cap += 8192;
        }
        got = read(out[0], text + n, cap - n - 1);
        if (got < 0 && errno == EINTR) continue;
        if (got <= 0) break;
        n += (size_t)got;
    }
    close(out[0]);
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
    if (text != NULL) text[n] = '\0';
    if (text == NULL || !WIFEXITED(status) || WEXITSTATUS(status) != 0) {
        *error = format("%s=%s: %s did not answer where its libpython and site-packages are (exit status %d)",
                        ENV_VAR, given, exe, WIFEXITED(status) ? WEXITSTATUS(status) : -1);
        free(text);
        free(exe);
        return 0;
    }
    parse_info(p, text);
    free(text);
    p->source = format("%s=%s (%s)", ENV_VAR, given, exe);
    free(exe);
    return 1;
}

/* The Python to load: $LINKDAMP_FMU_PYTHON, else resources/linkdamp_python.txt. */
static int choose_python(const char *resources, PythonInfo *p, char **error)
{
    const char *given = getenv(ENV_VAR);
    char *record_path, *text;
    if (given != NULL && given[0] != '\0') {
        if (!ask_python(given, p, error)) return 0;
    } else {
        record_path = format("%s/%s", resources, RECORD_FILE);
        text = record_path != NULL ? read_file(record_path, 1 << 16) : NULL;
        if (text == NULL) {
            *error = format("the process runs no Python and the FMU's record of the Python it was built with (%s) "
                            "cannot be read (%s); set %s to a python executable or a virtual environment "
                            "(Python >= 3.10 with numpy and scipy)",
                            record_path != NULL ? record_path : RECORD_FILE, strerror(errno), ENV_VAR);
            free(record_path);
            return 0;
        }
        parse_info(p, text);
        free(text);
        p->source = format("the build record %s", record_path);
        free(record_path);
    }
    if (p->version == NULL || p->libpython == NULL || p->home == NULL || p->stdlib == NULL) {
        *error = format("%s does not give version, libpython, home and stdlib", p->source);
        return 0;
    }
    if (p->libpython[0] == '\0') {
        *error = format("the Python of %s (%s, version %s) has no shared libpython (it was built without "
                        "--enable-shared), so it cannot be loaded into this process; set %s to a python "
                        "executable or a virtual environment of a Python >= 3.10 built with a shared library",
                        p->source, p->executable != NULL ? p->executable : p->home, p->version, ENV_VAR);
        return 0;
    }
    return 1;
}

/* ------------------------------------------------------------------------ */
/* Starting the interpreter (lock held)                                      */
/* ------------------------------------------------------------------------ */

static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static int python_ready;   /* an initialized interpreter is in the process */
static void *bridge;       /* handle of linkdamp_pybridge.so */

static void set_flag(void *lib, const char *name, int value)
{
    int *flag = (int *)dlsym(lib, name);
    if (flag != NULL) *flag = value;
}

/* Python literal of s: bytes.fromhex('...').decode() (no quoting issues). */
static char *py_literal(const char *s)
{
    size_t i, n = strlen(s);
    char *out = (char *)malloc(2 * n + 40);
    char *q;
    if (out == NULL) return NULL;
    q = out + sprintf(out, "bytes.fromhex('");
    for (i = 0; i < n; i++) q += sprintf(q, "%02x", (unsigned char)s[i]);
    sprintf(q, "').decode()");
    return out;
}

/* A major.minor version >= 3.10 at the start of s, as major * 100 + minor. */
static int parse_version(const char *s)
{
    int major = 0, minor = 0;
    if (s == NULL || sscanf(s, "%d.%d", &major, &minor) != 2) return 0;
    return major * 100 + minor;
}

static int start_python(const char *resources, char **error)
{
    typedef int (*int_void)(void);
    typedef const char *(*str_void)(void);
    typedef wchar_t *(*decode_fn)(const char *, size_t *);
    typedef void (*set_home_fn)(const wchar_t *);
    typedef void (*init_fn)(int);
    typedef void *(*save_fn)(void);
    typedef int (*run_fn)(const char *, void *);
    PythonInfo p;
    void *lib;
    int fd, want, have;
    int_void is_initialized;
    str_void get_version;
    decode_fn decode;
    set_home_fn set_home;
    init_fn initialize;
    save_fn save_thread;
    run_fn run;
    char *landmark, *script = NULL;
    int ok = 0;

    is_initialized = (int_void)dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (is_initialized != NULL && is_initialized()) return 1; /* a Python host: use its interpreter */

    memset(&p, 0, sizeof p);
    if (!choose_python(resources, &p, error)) goto done;
    want = parse_version(p.version);
    if (want < 310) {
        *error = format("%s names Python %s; the FMU needs Python >= 3.10", p.source, p.version);
        goto done;
    }
    /* Serialize with the loaders of other FMUs in this process (their own
       mutexes do not see ours): flock on a descriptor of our own conflicts
       with the other descriptors of the same file, even in one process. */
    fd = open(p.libpython, O_RDONLY | O_CLOEXEC);
    if (fd < 0) {
        *error = format("libpython %s (named by %s) cannot be opened: %s. Set %s to a python executable or a "
                        "virtual environment (Python >= 3.10 with numpy and scipy)",
                        p.libpython, p.source, strerror(errno), ENV_VAR);
        goto done;
    }
    while (flock(fd, LOCK_EX) != 0 && errno == EINTR) {
    }
    lib = dlopen(p.libpython, RTLD_NOW | RTLD_GLOBAL);
    if (lib == NULL) {
        *error = format("libpython %s (named by %s) cannot be loaded: %s. Set %s to a python executable or a "
                        "virtual environment (Python >= 3.10 with numpy and scipy)",
                        p.libpython, p.source, dlerror(), ENV_VAR);
        goto unlock;
    }
    is_initialized = (int_void)dlsym(lib, "Py_IsInitialized");
    get_version = (str_void)dlsym(lib, "Py_GetVersion");
    decode = (decode_fn)dlsym(lib, "Py_DecodeLocale");
    set_home = (set_home_fn)dlsym(lib, "Py_SetPythonHome");
    initialize = (init_fn)dlsym(lib, "Py_InitializeEx");
    save_thread = (save_fn)dlsym(lib, "PyEval_SaveThread");
    run = (run_fn)dlsym(lib, "PyRun_SimpleStringFlags");
    if (!is_initialized || !get_version || !decode || !initialize || !save_thread || !run) {
        *error = format("%s (named by %s) is not a libpython: it lacks the Python C API", p.libpython, p.source);
        goto unlock;
    }
    have = parse_version(get_version());
    if (have != want) {
        *error = format("%s (named by %s) is Python %s, but the record says %s", p.libpython, p.source,
                        get_version(), p.version);
        goto unlock;
    }
    if (is_initialized()) { /* another FMU's loader started it */
        ok = 1;
        goto unlock;
    }
    /* Py_InitializeEx aborts the process on an incomplete home: check first. */
    landmark = format("%s/os.py", p.stdlib);
    if (landmark == NULL || !is_file(landmark)) {
        *error = format("the standard library of %s is not at %s (no os.py); set %s to a python executable or "
                        "a virtual environment", p.source, p.stdlib, ENV_VAR);
        free(landmark);
        goto unlock;
    }
    free(landmark);
    set_flag(lib, "Py_IgnoreEnvironmentFlag", 1); /* PYTHONHOME/PYTHONPATH of the host do not apply */
    set_flag(lib, "Py_NoSiteFlag", 1);            /* only the chosen environment's site-packages */
    set_flag(lib, "Py_NoUserSiteDirectory", 1);
    set_flag(lib, "Py_DontWriteBytecodeFlag", 1); /* no __pycache__ in the FMU's extraction folder */
    if (set_home != NULL) {
        wchar_t *home = decode(p.home, NULL); /* must stay allocated: Python keeps the pointer */
        if (home != NULL) set_home(home);
    }
    initialize(0);
    if (!is_initialized()) {
        *error = format("the Python of %s did not start", p.source);
        goto unlock;
    }
    /* The environment's site-packages (with their .pth files), then release the GIL. */
    {
        char *sites = p.sites != NULL ? copy_string(p.sites) : copy_string("");
        char *saveptr = NULL, *dir;
        char *exe = py_literal(p.executable != NULL ? p.executable : "");
        /* sys.executable: the python of that environment, not the host program */
        script = exe != NULL ? format("import site, sys\nif %s:\n    sys.executable = %s\n", exe, exe) : NULL;
        free(exe);
        for (dir = strtok_r(sites, "\n", &saveptr); dir != NULL && script != NULL;
             dir = strtok_r(NULL, "\n", &saveptr)) {
            char *lit = py_literal(dir);
            char *longer = lit != NULL ? format("%ssite.addsitedir(%s)\n", script, lit) : NULL;
            free(lit);
            free(script);
            script = longer;
        }
        free(sites);
    }
    if (script == NULL || run(script, NULL) != 0) {
        *error = format("the Python of %s started, but adding its site-packages (%s) failed", p.source,
                        p.sites != NULL ? p.sites : "none");
        (void)save_thread();
        ok = 1; /* the interpreter runs; the bridge reports what cannot be imported */
        goto unlock;
    }
    (void)save_thread();
    ok = 1;
unlock:
    flock(fd, LOCK_UN);
    close(fd);
done:
    free(script);
    free_info(&p);
    return ok;
}

/* ------------------------------------------------------------------------ */
/* The bridge's functions                                                    */
/* ------------------------------------------------------------------------ */

#define FMI2_CALLS(X)                                                                                       \
    X(fmi2SetDebugLogging) X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment)                    \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset)              \
    X(fmi2GetReal) X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal) X(fmi2SetInteger)    \
    X(fmi2SetBoolean) X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate) X(fmi2FreeFMUstate)            \
    X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate)                       \
    X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives) X(fmi2GetRealOutputDerivatives)          \
    X(fmi2DoStep) X(fmi2CancelStep) X(fmi2GetStatus) X(fmi2GetRealStatus) X(fmi2GetIntegerStatus)           \
    X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)

static struct {
#define FIELD(name) name##TYPE *name;
    FMI2_CALLS(FIELD)
#undef FIELD
} F;

static int load_bridge(char **error)
{
    Dl_info info;
    char *path, *slash;
    void *h;
    if (dladdr((void *)&load_bridge, &info) == 0 || info.dli_fname == NULL) {
        *error = copy_string("cannot find the path of this FMU binary (dladdr)");
        return 0;
    }
    path = copy_string(info.dli_fname);
    slash = path != NULL ? strrchr(path, '/') : NULL;
    if (slash != NULL) *slash = '\0';
    {
        char *full = format("%s/%s", slash != NULL ? path : ".", BRIDGE_FILE);
        free(path);
        path = full;
    }
    h = path != NULL ? dlopen(path, RTLD_NOW | RTLD_LOCAL) : NULL;
    if (h == NULL) {
        *error = format("cannot load the FMU's Python bridge %s: %s", path != NULL ? path : BRIDGE_FILE, dlerror());
        free(path);
        return 0;
    }
#define LOOKUP(name)                                                                                        \
    F.name = (name##TYPE *)dlsym(h, "linkdamp_py_" #name);                                                  \
    if (F.name == NULL) {                                                                                   \
        *error = format("%s does not export linkdamp_py_%s", path, #name);                                  \
        free(path);                                                                                         \
        memset(&F, 0, sizeof F);                                                                            \
        return 0;                                                                                           \
    }
    FMI2_CALLS(LOOKUP)
#undef LOOKUP
    free(path);
    bridge = h;
    return 1;
}

/* ------------------------------------------------------------------------ */
/* GUID check                                                                */
/* ------------------------------------------------------------------------ */

#include "fmi_uri.h" /* uri_to_path */

/* The guid attribute of <fmiModelDescription> in text (caller frees), or NULL. */
static char *model_guid(const char *text)
{
    const char *start = strstr(text, "<fmiModelDescription");
    const char *end = start != NULL ? strchr(start, '>') : NULL;
    const char *p = start;
    while (p != NULL && end != NULL && (p = strstr(p, "guid")) != NULL && p < end) {
        const char *q = p + 4;
        char quote;
        if (p[-1] != ' ' && p[-1] != '\t' && p[-1] != '\n' && p[-1] != '\r') {
            p = q;
            continue;
        }
        while (*q == ' ' || *q == '\t' || *q == '\n' || *q == '\r') q++;
        if (*q != '=') {
            p = q;
            continue;
        }
        q++;
        while (*q == ' ' || *q == '\t' || *q == '\n' || *q == '\r') q++;
        quote = *q;
        if (quote == '"' || quote == '\'') {
            const char *close = strchr(q + 1, quote);
            if (close != NULL && close < end) {
                char *guid = (char *)malloc((size_t)(close - q));
                if (guid != NULL) {
                    memcpy(guid, q + 1, (size_t)(close - q - 1));
                    guid[close - q - 1] = '\0';
                }
                return guid;
            }
        }
        return NULL;
    }
    return NULL;
}

/* The FMU's GUID: from ../modelDescription.xml, or, where the importer has
   extracted only binaries/ and resources/ (fmpy's simulate_fmu does), from
   resources/modelGUID.txt (a copy written by build/build.py). */
static int check_guid(const char *resources, const char *given, char **error)
{
    char *md_path = format("%s/../modelDescription.xml", resources);
    char *copy_path = format("%s/" GUID_FILE, resources);
    char *text = md_path != NULL ? read_file(md_path, 1 << 24) : NULL;
    char *guid = text != NULL ? model_guid(text) : NULL;
    const char *from = md_path;
    int ok = 0;
    if (text == NULL && copy_path != NULL && (text = read_file(copy_path, 4096)) != NULL) {
        size_t n = strcspn(text, "\r\n");
        text[n] = '\0';
        guid = copy_string(text);
        from = copy_path;
    }
    if (text == NULL) {
        *error = format("cannot read %s nor %s to check the GUID; fmuResourceLocation must be the FMU's resources "
                        "folder", md_path != NULL ? md_path : "modelDescription.xml",
                        copy_path != NULL ? copy_path : GUID_FILE);
    } else if (guid == NULL) {
        *error = format("%s has no guid attribute", from);
    } else if (given == NULL || strcmp(given, guid) != 0) {
        *error = format("fmuGUID %s does not match the guid %s of %s: the importer uses the model description "
                        "of another FMU or another build", given != NULL ? given : "(null)", guid, from);
    } else {
        ok = 1;
    }
    free(guid);
    free(text);
    free(md_path);
    free(copy_path);
    return ok;
}

/* ------------------------------------------------------------------------ */
/* FMI 2.0 functions                                                         */
/* ------------------------------------------------------------------------ */

FMI2_Export const char *fmi2GetTypesPlatform(void)
{
    return fmi2TypesPlatform;
}

FMI2_Export const char *fmi2GetVersion(void)
{
    return fmi2Version;
}

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                          fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn)
{
    char *resources, *error = NULL;
    int ok;
    if (functions == NULL) return NULL;
    if (fmuResourceLocation == NULL || fmuResourceLocation[0] == '\0') {
        log_text(functions, instanceName, fmi2Error, "fmi2Instantiate: fmuResourceLocation is required");
        return NULL;
    }
    resources = uri_to_path(fmuResourceLocation);
    if (resources == NULL) return NULL;
    ok = check_guid(resources, fmuGUID, &error);
    if (ok) {
        pthread_mutex_lock(&lock);
        if (!python_ready) python_ready = start_python(resources, &error);
        ok = python_ready && (bridge != NULL || load_bridge(&error));
        pthread_mutex_unlock(&lock);
    }
    free(resources);
    if (error != NULL) {
        char *text = format("fmi2Instantiate: %s", error);
        log_text(functions, instanceName, ok ? fmi2Warning : fmi2Error, text != NULL ? text : error);
        free(text);
        free(error);
    }
    if (!ok) return NULL;
    return F.fmi2Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, functions, visible, loggingOn);
}

/* Every other function: forwarded; fmi2Error if no instance was ever created
   (then c cannot be one of ours). */
#define FORWARD(name, params, args)                                                                         \
    FMI2_Export fmi2Status name params                                                                      \
    {                                                                                                       \
        if (F.name == NULL || c == NULL) return fmi2Error;                                                  \
        return F.name args;                                                                                 \
    }

FMI2_Export void fmi2FreeInstance(fmi2Component c)
{
    if (F.fmi2FreeInstance != NULL && c != NULL) F.fmi2FreeInstance(c);
}

FORWARD(fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]), (c, on, n, cats))
FORWARD(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0, fmi2Boolean stopDef,
                              fmi2Real stop), (c, tolDef, tol, t0, stopDef, stop))
FORWARD(fmi2EnterInitializationMode, (fmi2Component c), (c))
FORWARD(fmi2ExitInitializationMode, (fmi2Component c), (c))
FORWARD(fmi2Terminate, (fmi2Component c), (c))
FORWARD(fmi2Reset, (fmi2Component c), (c))
FORWARD(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (c, vr, n, v))
FORWARD(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (c, vr, n, v))
FORWARD(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (c, vr, n, v))
FORWARD(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (c, vr, n, v))
FORWARD(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (c, vr, n, v))
FORWARD(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),
        (c, vr, n, v))
FORWARD(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),
        (c, vr, n, v))
FORWARD(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),
        (c, vr, n, v))
FORWARD(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s))
FORWARD(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *n), (c, s, n))
FORWARD(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n), (c, s, b, n))
FORWARD(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s), (c, b, n, s))
FORWARD(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                       const fmi2ValueReference k[], size_t nk, const fmi2Real dk[], fmi2Real du[]),
        (c, u, nu, k, nk, dk, du))
FORWARD(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Integer order[], const fmi2Real v[]), (c, vr, n, order, v))
FORWARD(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], fmi2Real v[]), (c, vr, n, order, v))
FORWARD(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior), (c, t, h, noPrior))
FORWARD(fmi2CancelStep, (fmi2Component c), (c))
FORWARD(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Status *v), (c, s, v))
FORWARD(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Real *v), (c, s, v))
FORWARD(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Integer *v), (c, s, v))
FORWARD(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v), (c, s, v))
FORWARD(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind s, fmi2String *v), (c, s, v))
