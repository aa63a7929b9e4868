/*
 * pyfmi2_bridge.c: FMI 2.0 co-simulation functions that forward every call
 * to a pythonfmu `Fmi2Slave` subclass running in the process's Python
 * interpreter.
 *
 * Shipped as binaries/linux64/linkdamp_pybridge.so, its functions prefixed
 * linkdamp_py_; binaries/linux64/<id>.so is the loader (fmi2_loader.c), which
 * exports the FMI names, makes sure an interpreter runs and forwards here.
 * Replaces the binary pythonfmu 0.7.0 puts into every FMU (see
 * build/export/README.md). The Python side is pythonfmu's: resources/ hold
 * the slave script, the bundled `pythonfmu` package and `slavemodule.txt`, as
 * `pythonfmu build` writes them; they are imported through fmu_import.py
 * (embedded), so that each FMU runs its own bundled code.
 *
 * Design rules, each one fixing a defect of the original binary:
 *  1. No static C++ objects, no `__attribute__((destructor))`, no atexit
 *     handler: nothing of this library runs at process exit or at dlclose, so
 *     nothing can touch memory that exit handlers have already freed.
 *  2. The interpreter is never finalized by this library. Inside a Python host
 *     (fmpy, libcosimpy) it belongs to the host. In a host without Python
 *     the loader starts it once and leaves it to the OS at exit.
 *  3. A Python exception is reported as fmi2Error with the exception text in
 *     the log, and the instance stays usable (fmi2Reset, fmi2FreeInstance,
 *     getters). fmi2Fatal only when no instance can be created at all.
 *  4. do_step returning a false value gives fmi2Discard, as in pythonfmu; fmi2Terminated is
 *     then the slave's terminate_requested (false: the master may retry a smaller step).
 *  5. Log text reaches the logger callback with '%' escaped (never as a raw
 *     format string). Messages with status >= fmi2Warning are always
 *     forwarded; fmi2OK messages only with debug logging on and their
 *     category enabled (fmi2SetDebugLogging).
 *  6. FMU states are wrapped in a tagged struct so that a foreign pointer is
 *     refused instead of dereferenced.
 *  7. Every Python call runs under PyGILState_Ensure, so an importer may call
 *     from any thread; once the interpreter is finalizing, no Python object is
 *     touched (fmi2FreeInstance then only frees C memory).
 */
#define PY_SSIZE_T_CLEAN
#ifndef Py_LIMITED_API
#define Py_LIMITED_API 0x030A0000 /* stable ABI: one binary for Python >= 3.10 */
#endif
#include <Python.h>

#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

/* build/native.py compiles this file with -include linkdamp_generated.h (the
   embedded fmu_import.py) and, here, gives every FMI function the prefix
   linkdamp_py_: the loader (fmi2_loader.c) exports the plain names. */
#define LINKDAMP_BRIDGE_RENAME
#include "linkdamp_generated.h"
#undef LINKDAMP_BRIDGE_RENAME

#define BRIDGE_STATE_MAGIC 0x4C4B4446u /* "LKDF" */

typedef enum {
    METHOD_DO_STEP,
    METHOD_SET_REAL, METHOD_SET_INTEGER, METHOD_SET_BOOLEAN, METHOD_SET_STRING,
    METHOD_GET_REAL, METHOD_GET_INTEGER, METHOD_GET_BOOLEAN, METHOD_GET_STRING,
    METHOD_COUNT
} Method;

static const char *const METHOD_NAMES[METHOD_COUNT] = {
    "do_step", "set_real", "set_integer", "set_boolean", "set_string",
    "get_real", "get_integer", "get_boolean", "get_string",
};

typedef struct {
    size_t n;
    fmi2ValueReference *vr; /* a copy of the references of `tuple` */
    PyObject *tuple;        /* a tuple of n ints (NULL: none) */
    PyObject *plain;        /* slave.fmi_plain_names for `tuple` (a tuple of n names, or None); NULL: not asked */
} VrTuple;

typedef struct {
    fmi2CallbackFunctions cb; /* a copy: the importer's struct may not outlive the call */
    char *instance_name;
    char *resource_dir;
    char *guid;
    int visible;
    int logging_on;
    char **categories; /* enabled debug categories; none listed = all */
    size_t n_categories;
    PyObject *slave_class; /* the FMU's code: a _Code of fmu_import.py */
    PyObject *slave;
    PyObject *log_queue;
    PyObject *strings; /* keeps the last fmi2GetString results alive */
    /* the slave's bound methods of the calls a master makes at every step, looked up at their first
       call (NULL: not yet), and the tuple of the last valueReference list set and got: a master sets
       and gets the same lists at every step. Cleared whenever the slave object is replaced. */
    PyObject *methods[METHOD_COUNT];
    VrTuple vr_tuples[2]; /* 0: the last set, 1: the last get */
    PyObject *mode_name;  /* the str "_mode" (slave_stepping; NULL: not made yet) */
    int no_lean;          /* the slave has no _lean (not an ElasticLinkage): linkage_lean_step never applies */
    unsigned long *lean_counter; /* the import module's count of linkage_lean_step's steps (NULL: none) */
    double last_successful_time;
    int terminated;
} Bridge;

typedef struct {
    unsigned magic;
    PyObject *value;      /* what the slave's _get_fmu_state returned */
    PyObject *serialized; /* bytes cached by fmi2SerializedFMUstateSize */
} BridgeState;

/* ------------------------------------------------------------------------ */
/* Interpreter                                                              */
/* ------------------------------------------------------------------------ */

static pthread_once_t python_once = PTHREAD_ONCE_INIT;

static void python_start(void)
{
    if (!Py_IsInitialized()) {
        /* Host without its own interpreter: start one and release the GIL so
           that PyGILState_Ensure works from any thread. Rule 2: never
           finalized here. */
        Py_InitializeEx(0);
        (void)PyEval_SaveThread();
    }
}

static int python_running(void)
{
    return Py_IsInitialized();
}

/* ------------------------------------------------------------------------ */
/* Small helpers                                                            */
/* ------------------------------------------------------------------------ */

static char *copy_string(const char *s)
{
    size_t n;
    char *d;
    if (s == NULL) s = "";
    n = strlen(s);
    d = (char *)malloc(n + 1);
    if (d != NULL) memcpy(d, s, n + 1);
    return d;
}

static int category_enabled(const Bridge *b, const char *category)
{
    size_t i;
    if (!b->logging_on) return 0;
    if (b->n_categories == 0) return 1;
    for (i = 0; i < b->n_categories; i++) {
        if (strcmp(b->categories[i], "logAll") == 0) return 1;
        if (category != NULL && strcmp(b->categories[i], category) == 0) return 1;
    }
    return 0;
}

static void emit(const Bridge *b, fmi2Status status, const char *category, const char *text)
{
    /* The message argument is a printf format: pass the text with every '%'
       doubled and no arguments, so that importers that format it (as the
       standard says) and importers that print it as is both show the text. */
    size_t n = 0;
    const char *p;
    char *escaped, *q;
    if (b == NULL || b->cb.logger == NULL) return;
    if (status == fmi2OK && !category_enabled(b, category)) return;
    for (p = text; *p != '\0'; p++) n += (*p == '%') ? 2 : 1;
    escaped = (char *)malloc(n + 1);
    if (escaped == NULL) return;
    for (p = text, q = escaped; *p != '\0'; p++) {
        *q++ = *p;
        if (*p == '%') *q++ = '%';
    }
    *q = '\0';
    b->cb.logger(b->cb.componentEnvironment, b->instance_name, status, category, escaped);
    free(escaped);
}

/* printf into a buffer of the needed size: messages (tracebacks) are never cut. */
static void emitf(const Bridge *b, fmi2Status status, const char *category, const char *fmt, ...)
{
    va_list ap, aq;
    int n;
    char *text;
    va_start(ap, fmt);
    va_copy(aq, ap);
    n = vsnprintf(NULL, 0, fmt, aq);
    va_end(aq);
    text = n >= 0 ? (char *)malloc((size_t)n + 1) : NULL;
    if (text != NULL) {
        vsnprintf(text, (size_t)n + 1, fmt, ap);
        emit(b, status, category, text);
        free(text);
    }
    va_end(ap);
}

static const char *status_category(fmi2Status s)
{
    switch (s) {
        case fmi2Warning: return "logStatusWarning";
        case fmi2Discard: return "logStatusDiscard";
        case fmi2Error: return "logStatusError";
        case fmi2Fatal: return "logStatusFatal";
        default: return "logAll";
    }
}

/* UTF-8 text of str(obj); the caller frees it. Never fails (GIL held). */
static char *object_text(PyObject *obj)
{
    PyObject *s;
    const char *u;
    Py_ssize_t n;
    char *out;
    if (obj == NULL) return copy_string("");
    s = PyObject_Str(obj);
    if (s == NULL) {
        PyErr_Clear();
        return copy_string("<unprintable>");
    }
    u = PyUnicode_AsUTF8AndSize(s, &n);
    if (u == NULL) {
        PyErr_Clear();
        Py_DECREF(s);
        return copy_string("<unprintable>");
    }
    out = copy_string(u);
    Py_DECREF(s);
    return out;
}

/* Forward the messages queued by Fmi2Slave.log to the importer (GIL held). */
static void drain_log(Bridge *b)
{
    Py_ssize_t i, n;
    if (b->log_queue == NULL || !PyList_Check(b->log_queue)) return;
    n = PyList_Size(b->log_queue);
    for (i = 0; i < n; i++) {
        PyObject *item = PyList_GetItem(b->log_queue, i); /* borrowed */
        PyObject *st = PyObject_GetAttrString(item, "status");
        PyObject *cat = PyObject_GetAttrString(item, "category");
        PyObject *msg = PyObject_GetAttrString(item, "msg");
        long code = st != NULL ? PyLong_AsLong(st) : 0;
        char *category = NULL;
        char *text;
        fmi2Status status;
        if (PyErr_Occurred()) PyErr_Clear();
        status = (code >= fmi2OK && code <= fmi2Fatal) ? (fmi2Status)code : fmi2Warning;
        if (cat != NULL && cat != Py_None) category = object_text(cat);
        text = object_text(msg);
        emit(b, status, category != NULL ? category : status_category(status), text);
        free(category);
        free(text);
        Py_XDECREF(st);
        Py_XDECREF(cat);
        Py_XDECREF(msg);
    }
    if (n > 0 && PyList_SetSlice(b->log_queue, 0, n, NULL) != 0) PyErr_Clear();
}

/* Log the pending Python exception as fmi2Error and clear it (GIL held). */
static fmi2Status python_error(Bridge *b, const char *where)
{
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    PyObject *name = NULL;
    char *type_text, *value_text;
    char *trace = NULL;

    PyErr_Fetch(&type, &value, &tb);
    if (type == NULL) {
        emitf(b, fmi2Error, "logStatusError", "%s failed without a Python exception", where);
        return fmi2Error;
    }
    PyErr_NormalizeException(&type, &value, &tb);
    name = PyObject_GetAttrString(type, "__name__");
    if (name == NULL) PyErr_Clear();
    type_text = object_text(name != NULL ? name : type);
    value_text = object_text(value);

    if (b->logging_on) { /* the traceback only when the importer asked for debug output */
        PyObject *mod = PyImport_ImportModule("traceback");
        PyObject *lines = NULL, *joined = NULL, *sep = NULL;
        if (mod != NULL)
            lines = PyObject_CallMethod(mod, "format_exception", "(OOO)", type,
                                        value != NULL ? value : Py_None, tb != NULL ? tb : Py_None);
        if (lines != NULL) sep = PyUnicode_FromString("");
        if (sep != NULL) joined = PyUnicode_Join(sep, lines);
        if (joined != NULL) trace = object_text(joined);
        if (PyErr_Occurred()) PyErr_Clear();
        Py_XDECREF(joined);
        Py_XDECREF(sep);
        Py_XDECREF(lines);
        Py_XDECREF(mod);
    }

    if (trace != NULL)
        emitf(b, fmi2Error, "logStatusError", "%s: %s: %s\n%s", where, type_text, value_text, trace);
    else
        emitf(b, fmi2Error, "logStatusError", "%s: %s: %s", where, type_text, value_text);

    free(trace);
    free(type_text);
    free(value_text);
    Py_XDECREF(name);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
    return fmi2Error;
}

#include "fmi_uri.h" /* uri_to_path */

static char *read_first_line(const char *dir, const char *file)
{
    char path[4096];
    char line[512];
    FILE *f;
    size_t n;
    snprintf(path, sizeof path, "%s/%s", dir, file);
    f = fopen(path, "r");
    if (f == NULL) return NULL;
    if (fgets(line, sizeof line, f) == NULL) line[0] = '\0';
    fclose(f);
    n = strlen(line);
    while (n > 0 && (line[n - 1] == '\n' || line[n - 1] == '\r' || line[n - 1] == ' ')) line[--n] = '\0';
    return copy_string(line);
}

/* ------------------------------------------------------------------------ */
/* Loading the slave class and creating the instance (GIL held)            */
/* ------------------------------------------------------------------------ */

/* call_pointers(function, *pointers) -> int, a function of that module: the C function at the address
   `function` (an int) called with 1 to 6 pointer arguments (ints; 0 is NULL), `int f(void *, ...)`, its
   result returned; the GIL released during the call, as ctypes does. For the bundled code's compiled
   functions (linkdamp.fourbar.kernel): the same call as through a ctypes function, without ctypes'
   conversion of every argument at every call. Its address stays valid: the loader never closes this
   library (fmi2_loader.c). */
static PyObject *call_pointers(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    void *p[6] = {NULL, NULL, NULL, NULL, NULL, NULL};
    void *address;
    Py_ssize_t i;
    int result = 0;
    (void)self;
    if (nargs < 2 || nargs > 7) {
        PyErr_Format(PyExc_TypeError, "call_pointers(function, 1 to 6 pointers): %zd arguments", nargs);
        return NULL;
    }
    address = PyLong_AsVoidPtr(args[0]);
    if (address == NULL) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "call_pointers: a null function");
        return NULL;
    }
    for (i = 1; i < nargs; i++) {
        p[i - 1] = PyLong_AsVoidPtr(args[i]);
        if (p[i - 1] == NULL && PyErr_Occurred()) return NULL;
    }
    Py_BEGIN_ALLOW_THREADS
    switch (nargs - 1) {
        case 1: { int (*f)(void *); memcpy(&f, &address, sizeof f); result = f(p[0]); break; }
        case 2: { int (*f)(void *, void *); memcpy(&f, &address, sizeof f); result = f(p[0], p[1]); break; }
        case 3: { int (*f)(void *, void *, void *); memcpy(&f, &address, sizeof f); result = f(p[0], p[1], p[2]); break; }
        case 4: {
            int (*f)(void *, void *, void *, void *);
            memcpy(&f, &address, sizeof f);
            result = f(p[0], p[1], p[2], p[3]);
            break;
        }
        case 5: {
            int (*f)(void *, void *, void *, void *, void *);
            memcpy(&f, &address, sizeof f);
            result = f(p[0], p[1], p[2], p[3], p[4]);
            break;
        }
        default: {
            int (*f)(void *, void *, void *, void *, void *, void *);
            memcpy(&f, &address, sizeof f);
            result = f(p[0], p[1], p[2], p[3], p[4], p[5]);
        }
    }
    Py_END_ALLOW_THREADS
    return PyLong_FromLong(result);
}

/* ElasticLinkage lean steps taken in C (linkage_lean_step) by the bridges of every FMU in the process: the
   count of the bridge that made the import module (its _lean_counter, a capsule every bridge finds there) */
static unsigned long lean_taken;

/* lean_steps() -> int: how many steps linkage_lean_step took (the tests' check that it is taken) */
static PyObject *lean_steps(PyObject *self, PyObject *unused)
{
    (void)self;
    (void)unused;
    return PyLong_FromUnsignedLong(lean_taken);
}

static PyMethodDef IMPORT_MODULE_FUNCTIONS[] = {
    {"lean_steps", lean_steps, METH_NOARGS, "lean_steps() -> int: the ElasticLinkage steps taken by the bridge's "
     "lean step in C"},
    {"call_pointers", (PyCFunction)(void (*)(void))call_pointers, METH_FASTCALL,
     "call_pointers(function, *pointers) -> int: the C function at address `function` (int) called with 1 to 6 "
     "pointers (ints)"},
    {NULL, NULL, 0, NULL},
};

/* The shared module made from build/export/fmu_import.py (new reference), with call_pointers. */
#define IMPORT_MODULE "_linkdamp_fmu_import_1"
static PyObject *fmu_import(void)
{
    PyObject *modules = PyImport_GetModuleDict(); /* borrowed */
    PyObject *m, *dict, *builtins, *exec, *res, *other;
    m = PyDict_GetItemString(modules, IMPORT_MODULE); /* borrowed */
    if (m != NULL) {
        Py_INCREF(m);
        return m;
    }
    m = PyModule_New(IMPORT_MODULE);
    if (m == NULL) return NULL;
    if (PyModule_AddFunctions(m, IMPORT_MODULE_FUNCTIONS) != 0
        || PyModule_AddObject(m, "_lean_counter", PyCapsule_New(&lean_taken, "linkdamp.lean_taken", NULL)) != 0) {
        Py_DECREF(m);
        return NULL;
    }
    dict = PyModule_GetDict(m);      /* borrowed */
    builtins = PyEval_GetBuiltins(); /* borrowed */
    exec = builtins != NULL ? PyDict_GetItemString(builtins, "exec") : NULL;
    if (exec == NULL || PyDict_SetItemString(dict, "__builtins__", builtins) != 0) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_RuntimeError, "no builtins.exec");
        Py_DECREF(m);
        return NULL;
    }
    res = PyObject_CallFunction(exec, "sO", FMU_IMPORT_SOURCE, dict);
    if (res == NULL) {
        Py_DECREF(m);
        return NULL;
    }
    Py_DECREF(res);
    other = PyDict_GetItemString(modules, IMPORT_MODULE); /* made meanwhile by another FMU's bridge? */
    if (other != NULL) {
        Py_DECREF(m);
        Py_INCREF(other);
        return other;
    }
    if (PyDict_SetItemString(modules, IMPORT_MODULE, m) != 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}

/* b->slave_class = fmu_import.load(resources, module, guid): the FMU's own code. */
static int load_slave_class(Bridge *b)
{
    char *module_name;
    PyObject *importer;
    module_name = read_first_line(b->resource_dir, "slavemodule.txt");
    if (module_name == NULL || module_name[0] == '\0') {
        PyErr_Format(PyExc_FileNotFoundError, "no module name in %s/slavemodule.txt", b->resource_dir);
        free(module_name);
        return 0;
    }
    importer = fmu_import();
    if (importer != NULL) {
        PyObject *counter = PyObject_GetAttrString(importer, "_lean_counter");
        b->lean_counter = counter != NULL ? (unsigned long *)PyCapsule_GetPointer(counter, "linkdamp.lean_taken") : NULL;
        Py_XDECREF(counter);
        if (PyErr_Occurred()) PyErr_Clear();
        b->slave_class = PyObject_CallMethod(importer, "load", "(sss)", b->resource_dir, module_name, b->guid);
        Py_DECREF(importer);
    }
    free(module_name);
    return b->slave_class != NULL;
}

/* Drop the cached bound methods and valueReference tuples (GIL held). */
static void clear_call_cache(Bridge *b)
{
    size_t i;
    for (i = 0; i < METHOD_COUNT; i++) Py_CLEAR(b->methods[i]);
    Py_CLEAR(b->mode_name);
    b->no_lean = 0;
    for (i = 0; i < 2; i++) {
        Py_CLEAR(b->vr_tuples[i].plain);
        Py_CLEAR(b->vr_tuples[i].tuple);
        free(b->vr_tuples[i].vr);
        b->vr_tuples[i].vr = NULL;
        b->vr_tuples[i].n = 0;
    }
}

/* The slave's bound method `which` (borrowed; NULL with an exception set if it has none). */
static PyObject *slave_method(Bridge *b, Method which)
{
    if (b->methods[which] == NULL) b->methods[which] = PyObject_GetAttrString(b->slave, METHOD_NAMES[which]);
    return b->methods[which];
}

/* Construct a fresh slave object (instantiate and reset). */
static int create_slave(Bridge *b)
{
    PyObject *args, *kwargs, *slave, *queue;
    args = PyTuple_New(0);
    kwargs = Py_BuildValue("{s:s,s:s,s:O}", "instance_name", b->instance_name, "resources",
                           b->resource_dir, "visible", b->visible ? Py_True : Py_False);
    slave = (args != NULL && kwargs != NULL)
                ? PyObject_CallMethod(b->slave_class, "create", "(sO)", b->resource_dir, kwargs)
                : NULL;
    Py_XDECREF(args);
    Py_XDECREF(kwargs);
    if (slave == NULL) return 0;
    queue = PyObject_CallMethod(slave, "_get_log_queue", NULL);
    if (queue == NULL) {
        Py_DECREF(slave);
        return 0;
    }
    clear_call_cache(b); /* the old object's methods */
    Py_XDECREF(b->slave);
    Py_XDECREF(b->log_queue);
    b->slave = slave;
    b->log_queue = queue;
    b->last_successful_time = NAN;
    b->terminated = 0;
    return 1;
}

static void free_bridge(Bridge *b)
{
    size_t i;
    if (b == NULL) return;
    if (python_running()) { /* rule 7: no Python object is touched once finalizing */
        PyGILState_STATE gil = PyGILState_Ensure();
        clear_call_cache(b);
        Py_XDECREF(b->strings);
        Py_XDECREF(b->log_queue);
        Py_XDECREF(b->slave);
        Py_XDECREF(b->slave_class);
        PyGILState_Release(gil);
    }
    free(b->vr_tuples[0].vr); /* NULL once cleared above */
    free(b->vr_tuples[1].vr);
    for (i = 0; i < b->n_categories; i++) free(b->categories[i]);
    free(b->categories);
    free(b->instance_name);
    free(b->resource_dir);
    free(b->guid);
    free(b);
}

/* ------------------------------------------------------------------------ */
/* Call plumbing                                                            */
/* ------------------------------------------------------------------------ */

/* Take the GIL for a call on instance c; 0 if the call cannot be made. */
static int enter(Bridge *b, const char *where, PyGILState_STATE *gil)
{
    if (b == NULL) return 0;
    if (!python_running()) {
        emitf(b, fmi2Error, "logStatusError", "%s: the Python interpreter is not running", where);
        return 0;
    }
    *gil = PyGILState_Ensure();
    if (b->slave == NULL) {
        PyGILState_Release(*gil);
        emitf(b, fmi2Error, "logStatusError", "%s: no slave object (a failed fmi2Reset?)", where);
        return 0;
    }
    return 1;
}

static fmi2Status leave(Bridge *b, PyGILState_STATE gil, fmi2Status status)
{
    drain_log(b);
    PyGILState_Release(gil);
    return status;
}

/* Call slave.method(*args) where args is built from fmt; result discarded. */
static fmi2Status call_method(fmi2Component c, const char *where, const char *method, const char *fmt, ...)
{
    Bridge *b = (Bridge *)c;
    PyGILState_STATE gil;
    PyObject *func, *args = NULL, *res = NULL;
    va_list ap;
    fmi2Status status = fmi2OK;
    if (!enter(b, where, &gil)) return fmi2Error;
    func = PyObject_GetAttrString(b->slave, method);
    if (func != NULL && fmt != NULL) {
        va_start(ap, fmt);
        args = Py_VaBuildValue(fmt, ap);
        va_end(ap);
    }
    if (func != NULL && (fmt == NULL || args != NULL)) res = PyObject_CallObject(func, args);
    if (res == NULL) status = python_error(b, where);
    Py_XDECREF(res);
    Py_XDECREF(args);
    Py_XDECREF(func);
    return leave(b, gil, status);
}

static PyObject *vr_list(const fmi2ValueReference vr[], size_t nvr)
{
    size_t i;
    PyObject *list = PyList_New((Py_ssize_t)nvr);
    if (list == NULL) return NULL;
    for (i = 0; i < nvr; i++) {
        PyObject *v = PyLong_FromUnsignedLong(vr[i]);
        if (v == NULL) {
            Py_DECREF(list);
            return NULL;
        }
        PyList_SetItem(list, (Py_ssize_t)i, v); /* steals v */
    }
    return list;
}

/* The valueReferences as a tuple of ints (new reference): the one of the last call of this
   direction (slot 0 set, 1 get) if the references are the same, else a new one, kept for the next. */
static PyObject *vr_tuple(Bridge *b, int slot, const fmi2ValueReference vr[], size_t nvr)
{
    VrTuple *cache = &b->vr_tuples[slot];
    fmi2ValueReference *copy;
    PyObject *tuple;
    if (cache->tuple != NULL && cache->n == nvr && memcmp(cache->vr, vr, nvr * sizeof *vr) == 0) {
        Py_INCREF(cache->tuple);
        return cache->tuple;
    }
    {
        PyObject *list = vr_list(vr, nvr); /* a new list only when the references change */
        tuple = list != NULL ? PyList_AsTuple(list) : NULL;
        Py_XDECREF(list);
    }
    if (tuple == NULL) return NULL;
    copy = (fmi2ValueReference *)malloc(nvr * sizeof *vr);
    if (copy != NULL) { /* else: not kept, the call goes on */
        memcpy(copy, vr, nvr * sizeof *vr);
        Py_CLEAR(cache->plain);
        Py_XDECREF(cache->tuple);
        free(cache->vr);
        cache->vr = copy;
        cache->n = nvr;
        cache->tuple = tuple;
        Py_INCREF(tuple);
    }
    return tuple;
}

typedef enum { KIND_REAL, KIND_INTEGER, KIND_BOOLEAN, KIND_STRING } Kind;


/* The attribute names that fmi2SetReal (slot 0) or fmi2GetReal (slot 1) of the references `vrs` (the
   tuple vr_tuple kept in that slot) may write or read directly: slave.fmi_plain_names(call, vrs), asked
   once per list (TableSlave: set_real of Real inputs only, which accepts any float; get_real of Real
   variables, which in step mode only reads them). Borrowed; NULL: call the slave's method (a slave
   without fmi_plain_names, a list it declines, another list than the kept one). */
static PyObject *plain_names(Bridge *b, int slot, const char *call, PyObject *vrs)
{
    VrTuple *cache = &b->vr_tuples[slot];
    if (cache->tuple != vrs) return NULL;
    if (cache->plain == NULL) {
        PyObject *names = NULL;
        PyObject *method = PyObject_GetAttrString(b->slave, "fmi_plain_names");
        if (method != NULL) names = PyObject_CallFunction(method, "(sO)", call, vrs);
        Py_XDECREF(method);
        if (PyErr_Occurred()) PyErr_Clear();
        if (names != NULL && PyTuple_Check(names) && PyTuple_Size(names) == (Py_ssize_t)cache->n) {
            Py_ssize_t i;
            for (i = 0; i < PyTuple_Size(names); i++)
                if (!PyUnicode_Check(PyTuple_GetItem(names, i))) break;
            if (i == PyTuple_Size(names)) cache->plain = names;
        }
        if (cache->plain == NULL) {
            Py_XDECREF(names);
            Py_INCREF(Py_None);
            cache->plain = Py_None;
        }
    }
    return cache->plain != Py_None ? cache->plain : NULL;
}

/* 1 if the slave is in step mode (its _mode is "step"), else 0 (GIL held; never fails). */
static int slave_stepping(Bridge *b)
{
    PyObject *mode;
    if (b->mode_name == NULL) b->mode_name = PyUnicode_InternFromString("_mode"); /* once, not a str per call */
    mode = b->mode_name != NULL ? PyObject_GetAttr(b->slave, b->mode_name) : NULL;
    int stepping = mode != NULL && PyUnicode_Check(mode) && PyUnicode_CompareWithASCIIString(mode, "step") == 0;
    Py_XDECREF(mode);
    if (PyErr_Occurred()) PyErr_Clear();
    return stepping;
}

static fmi2Status set_values(fmi2Component c, const char *where, Kind kind, const fmi2ValueReference vr[],
                             size_t nvr, const void *values)
{
    Bridge *b = (Bridge *)c;
    PyGILState_STATE gil;
    PyObject *vrs = NULL, *vals = NULL, *res = NULL;
    fmi2Status status = fmi2OK;
    size_t i;
    if (nvr == 0) return fmi2OK;
    if (vr == NULL || values == NULL) {
        emitf(b, fmi2Error, "logStatusError", "%s: null array for %zu values", where, nvr);
        return fmi2Error;
    }
    if (!enter(b, where, &gil)) return fmi2Error;
    vrs = vr_tuple(b, 0, vr, nvr);
    if (kind == KIND_REAL && vrs != NULL) {
        PyObject *names = plain_names(b, 0, "set_real", vrs);
        if (names != NULL) { /* Real inputs: every float accepted, written as set_real would */
            PyObject *few[8] = {NULL}; /* a master's few inputs: no allocation per call */
            PyObject **made = nvr <= 8 ? few : (PyObject **)calloc(nvr, sizeof *made);
            for (i = 0; made != NULL && i < nvr; i++) {
                made[i] = PyFloat_FromDouble(((const fmi2Real *)values)[i]);
                if (made[i] == NULL) break;
            }
            for (i = 0; made != NULL && !PyErr_Occurred() && i < nvr; i++)
                if (PyObject_SetAttr(b->slave, PyTuple_GetItem(names, (Py_ssize_t)i), made[i]) != 0) break;
            if (made == NULL) PyErr_NoMemory();
            for (i = 0; made != NULL && i < nvr; i++) Py_XDECREF(made[i]);
            if (made != few) free(made);
            if (PyErr_Occurred()) status = python_error(b, where);
            Py_DECREF(vrs);
            return leave(b, gil, status);
        }
    }
    vals = PyList_New((Py_ssize_t)nvr);
    for (i = 0; vrs != NULL && vals != NULL && i < nvr; i++) {
        PyObject *v = NULL;
        switch (kind) {
            case KIND_REAL: v = PyFloat_FromDouble(((const fmi2Real *)values)[i]); break;
            case KIND_INTEGER: v = PyLong_FromLong(((const fmi2Integer *)values)[i]); break;
            case KIND_BOOLEAN: v = PyBool_FromLong(((const fmi2Boolean *)values)[i] != fmi2False); break;
            case KIND_STRING: {
                fmi2String s = ((const fmi2String *)values)[i];
                if (s == NULL) PyErr_Format(PyExc_ValueError, "null string for valueReference %u", vr[i]);
                else v = PyUnicode_FromString(s);
                break;
            }
        }
        if (v == NULL) break;
        PyList_SetItem(vals, (Py_ssize_t)i, v);
    }
    if (!PyErr_Occurred() && vrs != NULL && vals != NULL) {
        PyObject *setter = slave_method(b, (Method)(METHOD_SET_REAL + kind));
        if (setter != NULL) res = PyObject_CallFunctionObjArgs(setter, vrs, vals, NULL);
    }
    if (res == NULL) status = python_error(b, where);
    Py_XDECREF(res);
    Py_XDECREF(vals);
    Py_XDECREF(vrs);
    return leave(b, gil, status);
}

static fmi2Status get_values(fmi2Component c, const char *where, Kind kind, const fmi2ValueReference vr[],
                             size_t nvr, void *values)
{
    Bridge *b = (Bridge *)c;
    PyGILState_STATE gil;
    PyObject *vrs, *res = NULL;
    fmi2Status status = fmi2OK;
    size_t i;
    if (nvr == 0) return fmi2OK;
    if (vr == NULL || values == NULL) {
        emitf(b, fmi2Error, "logStatusError", "%s: null array for %zu values", where, nvr);
        return fmi2Error;
    }
    if (!enter(b, where, &gil)) return fmi2Error;
    vrs = vr_tuple(b, 1, vr, nvr);
    if (kind == KIND_REAL && vrs != NULL) {
        PyObject *names = plain_names(b, 1, "get_real", vrs);
        if (names != NULL && slave_stepping(b)) { /* read as get_real reads them in step mode */
            for (i = 0; i < nvr; i++) {
                PyObject *item = PyObject_GetAttr(b->slave, PyTuple_GetItem(names, (Py_ssize_t)i));
                double d = item != NULL ? PyFloat_AsDouble(item) : 0.0;
                Py_XDECREF(item);
                if (PyErr_Occurred()) break;
                ((fmi2Real *)values)[i] = d;
            }
            if (PyErr_Occurred()) status = python_error(b, where);
            Py_DECREF(vrs);
            return leave(b, gil, status);
        }
    }
    if (vrs != NULL) {
        PyObject *getter = slave_method(b, (Method)(METHOD_GET_REAL + kind));
        PyObject *returned = getter != NULL ? PyObject_CallFunctionObjArgs(getter, vrs, NULL) : NULL;
        if (returned != NULL && kind != KIND_STRING && PyList_CheckExact(returned)) {
            res = returned; /* read here and released: no copy needed */
        } else {
            if (returned != NULL) res = PySequence_List(returned); /* a list of ours owns the strings we point into */
            Py_XDECREF(returned);
        }
    }
    Py_XDECREF(vrs);
    if (res != NULL && PyList_Size(res) != (Py_ssize_t)nvr) {
        if (!PyErr_Occurred())
            PyErr_Format(PyExc_ValueError, "%s returned %zd values for %zu references",
                         METHOD_NAMES[METHOD_GET_REAL + kind], PyList_Size(res), nvr);
        Py_CLEAR(res);
    }
    for (i = 0; res != NULL && i < nvr; i++) {
        PyObject *item = PyList_GetItem(res, (Py_ssize_t)i); /* borrowed: res is a list of nvr items */
        if (item == NULL) {
            Py_CLEAR(res);
            break;
        }
        switch (kind) {
            case KIND_REAL: ((fmi2Real *)values)[i] = PyFloat_AsDouble(item); break;
            case KIND_INTEGER: {
                long v = PyLong_AsLong(item);
                if (!PyErr_Occurred() && (v > 2147483647L || v < -2147483647L - 1))
                    PyErr_Format(PyExc_OverflowError, "valueReference %u: %ld does not fit fmi2Integer", vr[i], v);
                ((fmi2Integer *)values)[i] = (fmi2Integer)v;
                break;
            }
            case KIND_BOOLEAN: {
                int t = PyObject_IsTrue(item);
                ((fmi2Boolean *)values)[i] = t > 0 ? fmi2True : fmi2False;
                break;
            }
            case KIND_STRING:
                ((fmi2String *)values)[i] = PyUnicode_AsUTF8AndSize(item, NULL);
                break;
        }
        if (PyErr_Occurred()) Py_CLEAR(res);
    }
    if (res == NULL) {
        status = python_error(b, where);
    } else if (kind == KIND_STRING) {
        Py_XDECREF(b->strings); /* the pointers stay valid until the next call */
        b->strings = res;
        res = NULL;
    }
    Py_XDECREF(res);
    return leave(b, gil, status);
}

static BridgeState *as_state(Bridge *b, fmi2FMUstate s, const char *where)
{
    BridgeState *st = (BridgeState *)s;
    if (st == NULL || st->magic != BRIDGE_STATE_MAGIC) {
        emitf(b, fmi2Error, "logStatusError", "%s: not an FMU state of this FMU", where);
        return NULL;
    }
    return st;
}

/* Store value (a new reference) into *state, reusing a previous state. */
static int store_state(fmi2FMUstate *state, PyObject *value)
{
    BridgeState *st = (BridgeState *)*state;
    if (st != NULL && st->magic == BRIDGE_STATE_MAGIC) {
        Py_XDECREF(st->value);
        Py_CLEAR(st->serialized);
    } else {
        st = (BridgeState *)calloc(1, sizeof *st);
        if (st == NULL) return 0;
        st->magic = BRIDGE_STATE_MAGIC;
    }
    st->value = value;
    *state = st;
    return 1;
}

/* ------------------------------------------------------------------------ */
/* FMI 2.0 functions                                                        */
/* ------------------------------------------------------------------------ */

const char *fmi2GetTypesPlatform(void)
{
    return fmi2TypesPlatform;
}

const char *fmi2GetVersion(void)
{
    return fmi2Version;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Bridge *b;
    PyGILState_STATE gil;
    int ok;
    if (functions == NULL) return NULL;
    b = (Bridge *)calloc(1, sizeof *b);
    if (b == NULL) return NULL;
    b->cb = *functions;
    b->instance_name = copy_string(instanceName);
    b->resource_dir = uri_to_path(fmuResourceLocation);
    b->guid = copy_string(fmuGUID);
    b->visible = visible != fmi2False;
    b->logging_on = loggingOn != fmi2False;
    b->last_successful_time = NAN;
    if (b->instance_name == NULL || b->guid == NULL) {
        free_bridge(b);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        emit(b, fmi2Fatal, "logStatusFatal", "fmi2Instantiate: this FMU supports co-simulation only");
        free_bridge(b);
        return NULL;
    }
    if (b->resource_dir == NULL || b->resource_dir[0] == '\0') {
        emit(b, fmi2Fatal, "logStatusFatal", "fmi2Instantiate: fmuResourceLocation is required");
        free_bridge(b);
        return NULL;
    }
    pthread_once(&python_once, python_start);
    if (!python_running()) {
        emit(b, fmi2Fatal, "logStatusFatal", "fmi2Instantiate: no Python interpreter");
        free_bridge(b);
        return NULL;
    }
    gil = PyGILState_Ensure();
    ok = load_slave_class(b) && create_slave(b);
    if (!ok) {
        python_error(b, "fmi2Instantiate");
        emit(b, fmi2Fatal, "logStatusFatal", "fmi2Instantiate: the slave could not be created");
    }
    drain_log(b);
    PyGILState_Release(gil);
    if (!ok) {
        free_bridge(b);
        return NULL;
    }
    return b;
}

void fmi2FreeInstance(fmi2Component c)
{
    free_bridge((Bridge *)c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Bridge *b = (Bridge *)c;
    PyGILState_STATE gil;
    PyObject *known = NULL;
    char **copy = NULL;
    size_t i;
    fmi2Status status = fmi2OK;
    if (b == NULL) return fmi2Error;
    if (nCategories > 0 && categories == NULL) {
        emit(b, fmi2Error, "logStatusError", "fmi2SetDebugLogging: categories is null");
        return fmi2Error;
    }
    if (!enter(b, "fmi2SetDebugLogging", &gil)) return fmi2Error;
    known = PyObject_GetAttrString(b->slave, "log_categories");
    if (known == NULL) PyErr_Clear();
    for (i = 0; known != NULL && i < nCategories; i++) {
        PyObject *key = PyUnicode_FromString(categories[i] != NULL ? categories[i] : "");
        int found = key != NULL ? PySequence_Contains(known, key) : -1;
        Py_XDECREF(key);
        if (found != 1) {
            PyErr_Clear();
            emitf(b, fmi2Error, "logStatusError",
                  "fmi2SetDebugLogging: unknown log category '%s' (see LogCategories)",
                  categories[i] != NULL ? categories[i] : "(null)");
            status = fmi2Error;
        }
    }
    Py_XDECREF(known);
    PyGILState_Release(gil);
    if (status != fmi2OK) return status;
    if (nCategories > 0) {
        copy = (char **)calloc(nCategories, sizeof *copy);
        if (copy == NULL) return fmi2Error;
        for (i = 0; i < nCategories; i++) copy[i] = copy_string(categories[i]);
    }
    for (i = 0; i < b->n_categories; i++) free(b->categories[i]);
    free(b->categories);
    b->categories = copy;
    b->n_categories = nCategories;
    b->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Bridge *b = (Bridge *)c;
    PyGILState_STATE gil;
    PyObject *stop, *tol, *res;
    fmi2Status status = fmi2OK;
    if (!enter(b, "fmi2SetupExperiment", &gil)) return fmi2Error;
    stop = stopTimeDefined ? PyFloat_FromDouble(stopTime) : (Py_INCREF(Py_None), Py_None);
    tol = toleranceDefined ? PyFloat_FromDouble(tolerance) : (Py_INCREF(Py_None), Py_None);
    res = (stop != NULL && tol != NULL)
              ? PyObject_CallMethod(b->slave, "setup_experiment", "(dOO)", startTime, stop, tol)
              : NULL;
    if (res == NULL) status = python_error(b, "fmi2SetupExperiment");
    Py_XDECREF(res);
    Py_XDECREF(stop);
    Py_XDECREF(tol);
    return leave(b, gil, status);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    return call_method(c, "fmi2EnterInitializationMode", "enter_initialization_mode", NULL);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    return call_method(c, "fmi2ExitInitializationMode", "exit_initialization_mode", NULL);
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    return call_method(c, "fmi2Terminate", "terminate", NULL);
}

fmi2Status fmi2Reset(fmi2Component c)
{
    Bridge *b = (Bridge *)c;
    PyGILState_STATE gil;
    fmi2Status status = fmi2OK;
    if (!enter(b, "fmi2Reset", &gil)) return fmi2Error;
    drain_log(b); /* messages of the old object first */
    if (!create_slave(b)) status = python_error(b, "fmi2Reset");
    return leave(b, gil, status);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    return set_values(c, "fmi2SetReal", KIND_REAL, vr, nvr, value);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    return set_values(c, "fmi2SetInteger", KIND_INTEGER, vr, nvr, value);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    return set_values(c, "fmi2SetBoolean", KIND_BOOLEAN, vr, nvr, value);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    return set_values(c, "fmi2SetString", KIND_STRING, vr, nvr, value);
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    return get_values(c, "fmi2GetReal", KIND_REAL, vr, nvr, value);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    return get_values(c, "fmi2GetInteger", KIND_INTEGER, vr, nvr, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    return get_values(c, "fmi2GetBoolean", KIND_BOOLEAN, vr, nvr, value);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    return get_values(c, "fmi2GetString", KIND_STRING, vr, nvr, value);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    Bridge *b = (Bridge *)c;
    PyGILState_STATE gil;
    PyObject *value;
    fmi2Status status = fmi2OK;
    if (state == NULL) return fmi2Error;
    if (!enter(b, "fmi2GetFMUstate", &gil)) return fmi2Error;
    value = PyObject_CallMethod(b->slave, "_get_fmu_state", NULL);
    if (value == NULL) {
        status = python_error(b, "fmi2GetFMUstate");
    } else if (!store_state(state, value)) {
        Py_DECREF(value);
        emit(b, fmi2Error, "logStatusError", "fmi2GetFMUstate: out of memory");
        status = fmi2Error;
    }
    return leave(b, gil, status);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    Bridge *b = (Bridge *)c;
    BridgeState *st;
    PyGILState_STATE gil;
    PyObject *res;
    fmi2Status status = fmi2OK;
    if (!enter(b, "fmi2SetFMUstate", &gil)) return fmi2Error;
    st = as_state(b, state, "fmi2SetFMUstate");
    if (st == NULL) return leave(b, gil, fmi2Error);
    res = PyObject_CallMethod(b->slave, "_set_fmu_state", "(O)", st->value);
    if (res == NULL) status = python_error(b, "fmi2SetFMUstate");
    Py_XDECREF(res);
    return leave(b, gil, status);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    Bridge *b = (Bridge *)c;
    BridgeState *st;
    PyGILState_STATE gil;
    if (state == NULL || *state == NULL) return fmi2OK;
    if (b == NULL) return fmi2Error;
    st = as_state(b, *state, "fmi2FreeFMUstate");
    if (st == NULL) return fmi2Error;
    if (python_running()) {
        gil = PyGILState_Ensure();
        Py_XDECREF(st->value);
        Py_XDECREF(st->serialized);
        PyGILState_Release(gil);
    }
    st->magic = 0;
    free(st);
    *state = NULL;
    return fmi2OK;
}

/* bytes of a state, cached in the state (GIL held); NULL with an exception. */
static PyObject *state_bytes(Bridge *b, BridgeState *st)
{
    if (st->serialized == NULL) {
        PyObject *bytes = PyObject_CallMethod(b->slave, "_fmu_state_to_bytes", "(O)", st->value);
        if (bytes != NULL && !PyBytes_Check(bytes)) {
            PyErr_SetString(PyExc_TypeError, "_fmu_state_to_bytes must return bytes");
            Py_CLEAR(bytes);
        }
        st->serialized = bytes;
    }
    return st->serialized;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    Bridge *b = (Bridge *)c;
    BridgeState *st;
    PyGILState_STATE gil;
    PyObject *bytes;
    if (size == NULL) return fmi2Error;
    if (!enter(b, "fmi2SerializedFMUstateSize", &gil)) return fmi2Error;
    st = as_state(b, state, "fmi2SerializedFMUstateSize");
    if (st == NULL) return leave(b, gil, fmi2Error);
    bytes = state_bytes(b, st);
    if (bytes == NULL) return leave(b, gil, python_error(b, "fmi2SerializedFMUstateSize"));
    *size = (size_t)PyBytes_Size(bytes);
    return leave(b, gil, fmi2OK);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte serializedState[], size_t size)
{
    Bridge *b = (Bridge *)c;
    BridgeState *st;
    PyGILState_STATE gil;
    PyObject *bytes;
    char *data = NULL;
    Py_ssize_t n = 0;
    if (serializedState == NULL && size > 0) return fmi2Error;
    if (!enter(b, "fmi2SerializeFMUstate", &gil)) return fmi2Error;
    st = as_state(b, state, "fmi2SerializeFMUstate");
    if (st == NULL) return leave(b, gil, fmi2Error);
    bytes = state_bytes(b, st);
    if (bytes == NULL || PyBytes_AsStringAndSize(bytes, &data, &n) != 0)
        return leave(b, gil, python_error(b, "fmi2SerializeFMUstate"));
    if ((size_t)n != size) {
        emitf(b, fmi2Error, "logStatusError",
              "fmi2SerializeFMUstate: buffer of %zu bytes, the state needs %zd (fmi2SerializedFMUstateSize)",
              size, n);
        return leave(b, gil, fmi2Error);
    }
    memcpy(serializedState, data, (size_t)n);
    return leave(b, gil, fmi2OK);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *state)
{
    Bridge *b = (Bridge *)c;
    PyGILState_STATE gil;
    PyObject *bytes, *value = NULL;
    fmi2Status status = fmi2OK;
    if (state == NULL || (serializedState == NULL && size > 0)) return fmi2Error;
    if (!enter(b, "fmi2DeSerializeFMUstate", &gil)) return fmi2Error;
    bytes = PyBytes_FromStringAndSize(serializedState, (Py_ssize_t)size);
    if (bytes != NULL) value = PyObject_CallMethod(b->slave, "_fmu_state_from_bytes", "(O)", bytes);
    Py_XDECREF(bytes);
    if (value == NULL) {
        status = python_error(b, "fmi2DeSerializeFMUstate");
    } else if (!store_state(state, value)) {
        Py_DECREF(value);
        status = fmi2Error;
    }
    return leave(b, gil, status);
}

/* The slave's bound method `name`, or NULL with an fmi2Error logged that names
   the missing method (GIL held; no Python exception left pending). */
static PyObject *optional_method(Bridge *b, const char *where, const char *name, const char *capability)
{
    PyObject *m = PyObject_GetAttrString(b->slave, name);
    if (m == NULL) {
        PyObject *type = PyObject_Type(b->slave);
        PyObject *tname = type != NULL ? PyObject_GetAttrString(type, "__name__") : NULL;
        char *text = object_text(tname);
        PyErr_Clear();
        emitf(b, fmi2Error, "logStatusError", "%s: the slave class %s has no method %s (%s)", where, text,
              name, capability);
        free(text);
        Py_XDECREF(tname);
        Py_XDECREF(type);
    }
    return m;
}

/* The n floats of a slave method's result `res` (a sequence) into out[], all converted before any is
   written (GIL held): 1, or 0 with an exception (NULL res: its exception; another length: one naming
   `method` and `what` the n values are for). */
static int reals_of_result(PyObject *res, const char *method, size_t n, const char *what, fmi2Real out[])
{
    PyObject *list = res != NULL ? PySequence_List(res) : NULL;
    size_t i;
    int ok;
    if (list != NULL && PyList_Size(list) != (Py_ssize_t)n) {
        PyErr_Format(PyExc_ValueError, "%s returned %zd values for %zu %s", method, PyList_Size(list), n, what);
        Py_CLEAR(list);
    }
    for (i = 0; list != NULL && i < n; i++) {
        (void)PyFloat_AsDouble(PyList_GetItem(list, (Py_ssize_t)i));
        if (PyErr_Occurred()) Py_CLEAR(list);
    }
    for (i = 0; list != NULL && i < n; i++) out[i] = PyFloat_AsDouble(PyList_GetItem(list, (Py_ssize_t)i));
    ok = list != NULL;
    Py_XDECREF(list);
    return ok;
}

/* [int(v[0]), ...] (GIL held); NULL with an exception. */
static PyObject *integer_list(const fmi2Integer v[], size_t n)
{
    size_t i;
    PyObject *list = PyList_New((Py_ssize_t)n);
    for (i = 0; list != NULL && i < n; i++) {
        PyObject *x = PyLong_FromLong(v[i]);
        if (x == NULL) {
            Py_CLEAR(list);
            break;
        }
        PyList_SetItem(list, (Py_ssize_t)i, x);
    }
    return list;
}

static PyObject *real_list(const fmi2Real v[], size_t n)
{
    size_t i;
    PyObject *list = PyList_New((Py_ssize_t)n);
    for (i = 0; list != NULL && i < n; i++) {
        PyObject *x = PyFloat_FromDouble(v[i]);
        if (x == NULL) {
            Py_CLEAR(list);
            break;
        }
        PyList_SetItem(list, (Py_ssize_t)i, x);
    }
    return list;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    /* slave.get_directional_derivative(unknown_vrs, known_vrs, seed) -> nUnknown floats */
    static const char where[] = "fmi2GetDirectionalDerivative";
    Bridge *b = (Bridge *)c;
    PyGILState_STATE gil;
    PyObject *func, *unknown = NULL, *known = NULL, *seed = NULL, *res = NULL;
    fmi2Status status = fmi2OK;
    if (nUnknown == 0) return fmi2OK;
    if (vUnknown_ref == NULL || dvUnknown == NULL || (nKnown > 0 && (vKnown_ref == NULL || dvKnown == NULL))) {
        emitf(b, fmi2Error, "logStatusError", "%s: null array (nUnknown=%zu, nKnown=%zu)", where, nUnknown, nKnown);
        return fmi2Error;
    }
    if (!enter(b, where, &gil)) return fmi2Error;
    func = optional_method(b, where, "get_directional_derivative", "providesDirectionalDerivative=false");
    if (func == NULL) return leave(b, gil, fmi2Error);
    unknown = vr_list(vUnknown_ref, nUnknown);
    known = vr_list(vKnown_ref, nKnown);
    seed = real_list(dvKnown, nKnown);
    if (unknown != NULL && known != NULL && seed != NULL)
        res = PyObject_CallFunctionObjArgs(func, unknown, known, seed, NULL);
    if (!reals_of_result(res, "get_directional_derivative", nUnknown, "unknowns", dvUnknown))
        status = python_error(b, where);
    Py_XDECREF(res);
    Py_XDECREF(seed);
    Py_XDECREF(known);
    Py_XDECREF(unknown);
    Py_DECREF(func);
    return leave(b, gil, status);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    /* slave.set_real_input_derivatives(vrs, orders, values); result ignored */
    static const char where[] = "fmi2SetRealInputDerivatives";
    Bridge *b = (Bridge *)c;
    PyGILState_STATE gil;
    PyObject *func, *vrs = NULL, *orders = NULL, *vals = NULL, *res = NULL;
    fmi2Status status = fmi2OK;
    if (nvr == 0) return fmi2OK;
    if (vr == NULL || order == NULL || value == NULL) {
        emitf(b, fmi2Error, "logStatusError", "%s: null array for %zu values", where, nvr);
        return fmi2Error;
    }
    if (!enter(b, where, &gil)) return fmi2Error;
    func = optional_method(b, where, "set_real_input_derivatives", "canInterpolateInputs=false");
    if (func == NULL) return leave(b, gil, fmi2Error);
    vrs = vr_list(vr, nvr);
    orders = integer_list(order, nvr);
    vals = real_list(value, nvr);
    if (vrs != NULL && orders != NULL && vals != NULL)
        res = PyObject_CallFunctionObjArgs(func, vrs, orders, vals, NULL);
    if (res == NULL) status = python_error(b, where);
    Py_XDECREF(res);
    Py_XDECREF(vals);
    Py_XDECREF(orders);
    Py_XDECREF(vrs);
    Py_DECREF(func);
    return leave(b, gil, status);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    /* slave.get_real_output_derivatives(vrs, orders) -> nvr floats (a slave without the method declares
       maxOutputDerivativeOrder=0: refused, naming it) */
    static const char where[] = "fmi2GetRealOutputDerivatives";
    Bridge *b = (Bridge *)c;
    PyGILState_STATE gil;
    PyObject *func, *vrs = NULL, *orders = NULL, *res = NULL;
    fmi2Status status = fmi2OK;
    if (nvr == 0) return fmi2OK;
    if (vr == NULL || order == NULL || value == NULL) {
        emitf(b, fmi2Error, "logStatusError", "%s: null array for %zu values", where, nvr);
        return fmi2Error;
    }
    if (!enter(b, where, &gil)) return fmi2Error;
    func = optional_method(b, where, "get_real_output_derivatives", "maxOutputDerivativeOrder=0");
    if (func == NULL) return leave(b, gil, fmi2Error);
    vrs = vr_list(vr, nvr);
    orders = integer_list(order, nvr);
    if (vrs != NULL && orders != NULL) res = PyObject_CallFunctionObjArgs(func, vrs, orders, NULL);
    if (!reals_of_result(res, "get_real_output_derivatives", nvr, "variables", value))
        status = python_error(b, where);
    Py_XDECREF(res);
    Py_XDECREF(orders);
    Py_XDECREF(vrs);
    Py_DECREF(func);
    return leave(b, gil, status);
}

/* ------------------------------------------------------------------------ */
/* ElasticLinkage's lean step in C (GIL held)                               */
/* ------------------------------------------------------------------------ */

/* ElasticLinkage.do_step's lean path (fmu_src/slaves/ElasticLinkage.py) written out against the same Python
   objects, for a slave whose _lean (its _Lean) carries c_step = (ldk_advance_block's address, the addresses of
   its view m, args, z_in, z_out and res (ReducedKernel.advancer's lean_step), the list `last`, the array
   z_out, the advancer's flag lists jerky, means, leaning): the same conditions, the same compiled call and
   check (ldk_advance_block's lean mode), the same commit, the same arithmetic (ISO C, no contraction: the
   bits of Python's floats), a step whose check fails taken by slave._general_step as do_step takes it.
   Returns 1 with *ok the step's result, 0 where it does not apply as written here (do_step then takes the
   step: its own lean path or the general one; nothing was changed), -1 with a Python exception. */
enum {
    N_LEAN, N_MODEL, N_INPUT_DERIVATIVES, N_MODE, N_LEAN_STEP, N_FAST_PATH, N_CRANK_SPEED, N_TIME, N_MEAN_READ,
    N_WARNED, N_CTM, N_STEPS, N_LOG_WARNINGS, N_GENERAL_STEP,
    N_RUN, N_C_STEP, N_SPEED_LO, N_SPEED_HI, N_ONE_STEP, N_STRAIN_LIMIT, N_MARGIN, N_TABLE1_HI, N_ELASTIC_C,
    N_ELASTIC_R, N_MEAN_TORQUE, N_INTEGRATOR,
    N_SPEED_DERIVATIVES, N_HISTORY, N_THETA, N_Z, N_KEPT, N_MOTION, N_MOTION_ARGS, N_T, N_TORQUE_MEAN, N_EXTRA,
    N_EXPONENTIALS, N_EXPONENTIAL_REUSE, N_KEEP_EXPONENTIAL, N_RECORD, N_COPY, N_STEP_STR, N_TABLE1, N_LOW, N_LAST,
    N_OUT0, /* the 11 outputs in the compiled step's order (_LEAN_OUTPUTS) */
    N_NAMES = N_OUT0 + 11
};
static const char *const LEAN_NAMES[N_NAMES] = {
    "_lean", "_model", "_input_derivatives", "_mode", "lean_step", "fast_path", "crank_speed", "_time", "_mean_read",
    "_warned", "_crank_torque_mean", "_steps", "log_step_warnings", "_general_step",
    "run", "c_step", "speed_lo", "speed_hi", "one_step", "strain_limit", "margin", "table1_hi", "elastic_c",
    "elastic_r", "mean_torque", "integrator",
    "speed_derivatives", "history", "theta", "z", "kept", "_motion", "_motion_args", "t", "_torque_mean", "extra",
    "exponentials", "exponential_reuse", "keep_exponential", "record", "copy", "step", "table1", "low", "last",
    "coupler_mid_strain", "rocker_mid_strain", "coupler_mid_strain_axial", "coupler_mid_strain_bending",
    "rocker_mid_strain_axial", "rocker_mid_strain_bending", "coupler_mid_deflection", "rocker_mid_deflection",
    "crank_angle", "rocker_angle", "crank_torque",
};
static PyObject *lean_names[N_NAMES]; /* interned, made once (never freed: rule 1) */

static int lean_names_ready(void)
{
    int i;
    if (lean_names[N_NAMES - 1] != NULL) return 1;
    for (i = 0; i < N_NAMES; i++)
        if (lean_names[i] == NULL && (lean_names[i] = PyUnicode_InternFromString(LEAN_NAMES[i])) == NULL) return 0;
    return 1;
}

/* a float's value into *d (its type exactly float, as do_step's type(x) is float), else 0 */
static int exact_float(PyObject *o, double *d)
{
    if (o == NULL || !PyFloat_CheckExact(o)) return 0;
    *d = PyFloat_AsDouble(o);
    return 1;
}

/* math.isclose(a, b, rel_tol=rel, abs_tol=abs_tol) (CPython's math_isclose_impl) */
static int is_close(double a, double b, double rel, double abs_tol)
{
    double diff;
    if (a == b) return 1;
    if (isinf(a) || isinf(b)) return 0;
    diff = fabs(b - a);
    return diff <= fabs(rel * b) || diff <= fabs(rel * a) || diff <= abs_tol;
}

static int set_item_bool(PyObject *list, int value)
{
    PyObject *v = value ? Py_True : Py_False;
    Py_INCREF(v);
    return PyList_SetItem(list, 0, v); /* steals v */
}

/* o.<name> (new reference; NULL: none): from o's instance dict d where it is there (the slave's and the run's
   attributes the lean path reads are plain instance attributes or class attributes, no descriptors), else
   getattr */
static PyObject *attr_of(PyObject *d, PyObject *o, int name)
{
    PyObject *v = PyDict_GetItemWithError(d, lean_names[name]); /* borrowed */
    if (v != NULL) {
        Py_INCREF(v);
        return v;
    }
    return PyErr_Occurred() ? NULL : PyObject_GetAttr(o, lean_names[name]);
}

/* v + n (a new reference; v's reference is released; NULL with the exception set where v is NULL or the sum
   fails): the lean path's counters, v += n */
static PyObject *plus_long(PyObject *v, long n)
{
    PyObject *count = v != NULL ? PyLong_FromLong(n) : NULL;
    PyObject *sum = count != NULL ? PyNumber_Add(v, count) : NULL;
    Py_XDECREF(count);
    Py_XDECREF(v);
    return sum;
}

/* d[name] = a new float v (o's instance dict: a plain attribute, as the Python lean path's stores) */
static int store_float(PyObject *d, int name, double v)
{
    PyObject *f = PyFloat_FromDouble(v);
    int r = f != NULL ? PyDict_SetItem(d, lean_names[name], f) : -1;
    Py_XDECREF(f);
    return r;
}

/* c_step: (ldk_advance_block's address, m, args, z_in, z_out, res, last, z_out.copy, jerky, means, leaning)
   of ReducedKernel.advancer, then of the _Lean: speed_lo, speed_hi, one_step, strain_limit, margin, table1_hi,
   elastic_c, elastic_r, mean_torque, integrator, HISTORY_MAX, _NEWEST */
enum { C_FN, C_M, C_ARGS, C_Z_IN, C_Z_OUT, C_RES, C_LAST, C_COPY, C_JERKY, C_MEANS, C_LEANING, C_SPEED_LO, C_SPEED_HI,
       C_ONE_STEP, C_LIMIT, C_MARGIN, C_TABLE1_HI, C_ELASTIC_C, C_ELASTIC_R, C_MEAN_TORQUE, C_INTEGRATOR,
       C_HISTORY_MAX, C_NEWEST, C_SIZE };

/* the float of c_step's item i (a float or a float subclass) into *v, else 0 */
static int spec_float(PyObject *spec, int i, double *v)
{
    PyObject *o = PyTuple_GetItem(spec, i);
    if (o == NULL || !PyFloat_Check(o)) return 0;
    *v = PyFloat_AsDouble(o);
    return 1;
}

/* time of history sample i (a list [t, w] of floats) into *v, else 0 */
static int sample_time(PyObject *history, Py_ssize_t i, double *v)
{
    PyObject *s = PyList_GetItem(history, i);
    return s != NULL && PyList_CheckExact(s) && PyList_Size(s) == 2 && exact_float(PyList_GetItem(s, 0), v);
}

static int linkage_lean_step(Bridge *b, double t, double h, int *ok)
{
    PyObject *slave = b->slave;
    PyObject *sd = NULL, *rd = NULL, *lean = NULL, *run = NULL, *o = NULL, *spec = NULL, *history = NULL;
    PyObject *kept = NULL, *speed_obj = NULL, *z0 = NULL, *z = NULL, *extra = NULL, *torque_mean = NULL;
    PyObject *tuple = NULL, *t_obj = NULL, *h_obj = NULL, *warned = NULL, *sample = NULL, *last;
    double speed, end, lo, hi, one_step, lim, theta, tj, wj, alpha, margin, table1_hi, elastic_c, elastic_r;
    double low = 0.0, kept_last = 0.0, t55, t57;
    double *args, *res;
    void *addr[6];
    int result = 0, truth, mean, i, fast_record = 0;
    long history_max, newest;
    Py_ssize_t n;

    if (b->no_lean || !lean_names_ready()) goto not_applicable;
    sd = PyObject_GenericGetDict(slave, NULL);
    if (sd == NULL || !PyDict_Check(sd)) goto not_applicable;
    /* do_step's conditions: a _Lean of this run with c_step, no input derivative of any order, step mode, the
       lean path on; type(step_size) is float always here */
    lean = attr_of(sd, slave, N_LEAN);
    if (lean == NULL) b->no_lean = 1;   /* another model's slave: not asked again */
    if (lean == NULL || lean == Py_None) goto not_applicable;
    spec = PyObject_GetAttr(lean, lean_names[N_C_STEP]);
    run = attr_of(sd, slave, N_MODEL);
    o = run != NULL ? PyObject_GetAttr(lean, lean_names[N_RUN]) : NULL;
    if (spec == NULL || !PyTuple_Check(spec) || PyTuple_Size(spec) != C_SIZE || o == NULL || o != run)
        goto not_applicable;
    Py_CLEAR(o);
    rd = PyObject_GenericGetDict(run, NULL);
    if (rd == NULL || !PyDict_Check(rd)) goto not_applicable;
    o = attr_of(sd, slave, N_INPUT_DERIVATIVES);
    if (o == NULL || (truth = PyObject_IsTrue(o)) != 0) goto not_applicable;
    Py_CLEAR(o);
    o = attr_of(rd, run, N_SPEED_DERIVATIVES);
    if (o != Py_None) goto not_applicable;
    Py_CLEAR(o);
    o = attr_of(sd, slave, N_MODE);
    if (o == NULL || !PyUnicode_Check(o) || PyUnicode_Compare(o, lean_names[N_STEP_STR]) != 0) goto not_applicable;
    Py_CLEAR(o);
    o = attr_of(sd, slave, N_LEAN_STEP);
    if (o == NULL || (truth = PyObject_IsTrue(o)) != 1) goto not_applicable;
    Py_CLEAR(o);
    o = attr_of(sd, slave, N_FAST_PATH);
    if (o == NULL || (truth = PyObject_IsTrue(o)) != 1) goto not_applicable;
    Py_CLEAR(o);
    /* a float input in range; one internal step, > 0; t the end of the last step as TableSlave.do_step accepts
       it; the newest history sample the base; the motion's fields finite */
    speed_obj = attr_of(sd, slave, N_CRANK_SPEED);
    if (!exact_float(speed_obj, &speed)) goto not_applicable;
    o = attr_of(sd, slave, N_TIME);
    if (!exact_float(o, &end)) goto not_applicable;
    Py_CLEAR(o);
    if (!spec_float(spec, C_SPEED_LO, &lo) || !spec_float(spec, C_SPEED_HI, &hi)
        || !spec_float(spec, C_ONE_STEP, &one_step) || !spec_float(spec, C_LIMIT, &lim)
        || !spec_float(spec, C_MARGIN, &margin) || !spec_float(spec, C_TABLE1_HI, &table1_hi)
        || !spec_float(spec, C_ELASTIC_C, &elastic_c) || !spec_float(spec, C_ELASTIC_R, &elastic_r))
        goto not_applicable;
    if (!(lo <= speed && speed <= hi && 0.0 < h && h <= one_step
          && (t == end || fabs(t - end) <= 1e-9 * h || is_close(t, end, 1e-9, 1e-9 * h))))
        goto not_applicable;
    history = attr_of(rd, run, N_HISTORY);
    if (history == NULL || !PyList_CheckExact(history) || (n = PyList_Size(history)) < 1) goto not_applicable;
    sample = PyList_GetItem(history, n - 1); /* borrowed */
    if (sample == NULL || !PyList_CheckExact(sample) || PyList_Size(sample) != 2
        || !exact_float(PyList_GetItem(sample, 0), &tj) || !exact_float(PyList_GetItem(sample, 1), &wj))
        goto not_applicable;
    o = attr_of(rd, run, N_THETA);
    if (!exact_float(o, &theta)) goto not_applicable;
    Py_CLEAR(o);
    if (!(tj <= (t - h) + 1e-9 * h) || t - tj == 0.0) goto not_applicable;   /* SNAP = 1e-9 */
    alpha = (speed - wj) / (t - tj);
    if (!isfinite(alpha + theta)) goto not_applicable;
    kept = attr_of(rd, run, N_KEPT);   /* made by the Python lean path (KeptHistory) */
    if (kept == NULL || kept == Py_None) goto not_applicable;
    /* KeptHistory.record's common case here (a full history, the newest candidate dropped), else its call */
    history_max = PyLong_AsLong(PyTuple_GetItem(spec, C_HISTORY_MAX));
    newest = PyLong_AsLong(PyTuple_GetItem(spec, C_NEWEST));
    if (PyErr_Occurred()) goto not_applicable;
    if (n == history_max && tj != t && newest >= 2 && newest + 1 < n) {
        PyObject *l = PyObject_GetAttr(kept, lean_names[N_LOW]), *k = PyObject_GetAttr(kept, lean_names[N_LAST]);
        double t54;   /* sample _NEWEST - 2 (the new last's base once _NEWEST is dropped) a sample too */
        fast_record = l != NULL && k != NULL && PyFloat_Check(l) && PyFloat_Check(k)
                      && sample_time(history, newest + 1, &t57) && sample_time(history, newest - 1, &t55)
                      && sample_time(history, newest - 2, &t54);
        if (fast_record) {
            low = PyFloat_AsDouble(l);
            kept_last = PyFloat_AsDouble(k);
            fast_record = (t57 - t55) < low && (t57 - t55) < kept_last;
        }
        Py_XDECREF(l);
        Py_XDECREF(k);
        if (PyErr_Occurred()) goto not_applicable;
    }
    /* the compiled call: z0 must be the array whose values z_out holds (the last lean step's) */
    z0 = attr_of(rd, run, N_Z);
    last = PyTuple_GetItem(spec, C_LAST);  /* borrowed */
    if (z0 == NULL || last == NULL || !PyList_CheckExact(last) || PyList_Size(last) != 1
        || PyList_GetItem(last, 0) != z0)
        goto not_applicable;
    for (i = 0; i < 6; i++) {
        addr[i] = PyLong_AsVoidPtr(PyTuple_GetItem(spec, i));
        if (addr[i] == NULL) goto not_applicable;
    }
    warned = attr_of(sd, slave, N_WARNED);
    t_obj = PyFloat_FromDouble(t);
    h_obj = PyFloat_FromDouble(h);
    if (warned == NULL || t_obj == NULL || h_obj == NULL) goto not_applicable;
    o = attr_of(sd, slave, N_MEAN_READ);
    if (o == NULL || (mean = PyObject_IsTrue(o)) < 0) goto not_applicable;
    Py_CLEAR(o);
    /* the block (ReducedKernel.advancer's lean_step) */
    args = (double *)addr[2];
    res = (double *)addr[5];
    args[0] = t + 0.0; args[1] = h; args[2] = 1.0; args[3] = t + h;
    args[4] = t; args[5] = theta; args[6] = speed; args[7] = alpha;
    args[8] = 0.0; args[9] = 0.0; args[10] = 0.0; args[11] = 0.0;
    args[12] = mean ? 0.0 : 1.0; args[13] = 2.0; args[14] = lim;
    if (set_item_bool(PyTuple_GetItem(spec, C_JERKY), 0) != 0 || set_item_bool(PyTuple_GetItem(spec, C_MEANS), mean) != 0
        || set_item_bool(PyTuple_GetItem(spec, C_LEANING), 1) != 0)
        goto error;
    {
        int (*f)(void *, void *, void *, void *, void *);
        void *fn = addr[0];
        memcpy(&f, &fn, sizeof f);
        Py_BEGIN_ALLOW_THREADS
        (void)f(addr[1], addr[2], addr[3], addr[4], addr[5]);
        Py_END_ALLOW_THREADS
    }
    if (res[19] == 0.0) {   /* not the lean step: the general path takes it, as do_step */
        Py_INCREF(Py_None);
        if (PyList_SetItem(last, 0, Py_None) != 0) goto error;
        o = PyObject_CallMethodObjArgs(slave, lean_names[N_GENERAL_STEP], t_obj, h_obj, NULL);
        if (o == NULL || (truth = PyObject_IsTrue(o)) < 0) goto error;
        *ok = truth;
        result = 1;
        goto done;
    }
    /* the commit (ElasticLinkage.do_step's) */
    z = PyObject_CallObject(PyTuple_GetItem(spec, C_COPY), NULL);
    if (z == NULL) goto error;
    Py_INCREF(z);
    if (PyList_SetItem(last, 0, z) != 0) goto error;
    extra = PyList_New(13);
    if (extra == NULL) goto error;
    for (i = 0; i < 13; i++) {
        PyObject *f = PyFloat_FromDouble(res[6 + i]);
        if (f == NULL) goto error;
        PyList_SetItem(extra, i, f); /* steals f */
    }
    if (res[3] != 0.0) {
        torque_mean = PyFloat_FromDouble((0.0 + h * res[5]) / h);
    } else {   /* pending (_pending_mean): (mean_torque, z0, z, t, h, theta, speed, alpha) */
        PyObject *items[8];
        items[0] = PyTuple_GetItem(spec, C_MEAN_TORQUE);
        items[1] = z0; items[2] = z; items[3] = t_obj; items[4] = h_obj;
        items[5] = PyFloat_FromDouble(theta); items[6] = PyFloat_FromDouble(speed); items[7] = PyFloat_FromDouble(alpha);
        torque_mean = PyTuple_New(8);
        for (i = 0; i < 8; i++) {
            if (i < 5) Py_XINCREF(items[i]);
            if (torque_mean == NULL || items[i] == NULL) { if (i >= 5) Py_XDECREF(items[i]); continue; }
            PyTuple_SetItem(torque_mean, i, items[i]); /* steals */
        }
        if (torque_mean != NULL && (items[5] == NULL || items[6] == NULL || items[7] == NULL)) Py_CLEAR(torque_mean);
    }
    if (torque_mean == NULL) goto error;
    tuple = PyTuple_New(4);
    if (tuple == NULL) goto error;
    Py_INCREF(t_obj);
    PyTuple_SetItem(tuple, 0, t_obj);
    PyTuple_SetItem(tuple, 1, PyFloat_FromDouble(theta));
    PyTuple_SetItem(tuple, 2, PyFloat_FromDouble(speed));
    PyTuple_SetItem(tuple, 3, PyFloat_FromDouble(alpha));
    if (PyErr_Occurred() || PyDict_SetItem(rd, lean_names[N_MOTION], Py_None) != 0
        || PyDict_SetItem(rd, lean_names[N_MOTION_ARGS], tuple) != 0 || PyDict_SetItem(rd, lean_names[N_Z], z) != 0
        || store_float(rd, N_T, t + h) != 0 || store_float(rd, N_THETA, theta + speed * h + 0.5 * alpha * h * h) != 0
        || PyDict_SetItem(sd, lean_names[N_MEAN_READ], Py_False) != 0
        || PyDict_SetItem(rd, lean_names[N_TORQUE_MEAN], torque_mean) != 0
        || PyDict_SetItem(rd, lean_names[N_EXTRA], extra) != 0)
        goto error;
    if (res[2] != 0.0) {   /* its new exponentials; the new one the kept one with exponential_reuse */
        PyObject *integrator = PyTuple_GetItem(spec, C_INTEGRATOR), *sum;
        sum = plus_long(PyObject_GetAttr(integrator, lean_names[N_EXPONENTIALS]), (long)res[2]);
        if (sum == NULL || PyObject_SetAttr(integrator, lean_names[N_EXPONENTIALS], sum) != 0) {
            Py_XDECREF(sum);
            goto error;
        }
        Py_DECREF(sum);
        o = PyObject_GetAttr(integrator, lean_names[N_EXPONENTIAL_REUSE]);
        if (o == NULL || (truth = PyObject_IsTrue(o)) < 0) goto error;
        Py_CLEAR(o);
        if (truth) {
            o = PyObject_CallMethodObjArgs(integrator, lean_names[N_KEEP_EXPONENTIAL], NULL);
            if (o == NULL) goto error;
            Py_CLEAR(o);
        }
    }
    if (fast_record) {   /* append [t, speed], drop sample _NEWEST, last = t(_NEWEST) - t(_NEWEST - 2) */
        PyObject *s = PyList_New(2), *gap;
        double a, c;
        if (s == NULL) goto error;
        Py_INCREF(t_obj);
        Py_INCREF(speed_obj);
        PyList_SetItem(s, 0, t_obj);
        PyList_SetItem(s, 1, speed_obj);
        truth = PyList_Append(history, s);
        Py_DECREF(s);
        if (truth != 0 || PySequence_DelItem(history, newest) != 0 || !sample_time(history, newest, &a)
            || !sample_time(history, newest - 2, &c))
            goto error;
        gap = PyFloat_FromDouble(a - c);
        truth = gap != NULL ? PyObject_SetAttr(kept, lean_names[N_LAST], gap) : -1;
        Py_XDECREF(gap);
        if (truth != 0) goto error;
    } else {
        o = PyObject_CallMethodObjArgs(kept, lean_names[N_RECORD], history, t_obj, speed_obj, NULL);
        if (o == NULL) goto error;
        Py_CLEAR(o);
    }
    for (i = 0; i < 11; i++)
        if (PyDict_SetItem(sd, lean_names[N_OUT0 + i], PyList_GetItem(extra, i)) != 0) goto error;
    if (PyDict_SetItem(sd, lean_names[N_CTM], torque_mean) != 0 || store_float(sd, N_TIME, t + h) != 0) goto error;
    {
        PyObject *sum = plus_long(attr_of(sd, slave, N_STEPS), 1);
        if (sum == NULL || PyDict_SetItem(sd, lean_names[N_STEPS], sum) != 0) {
            Py_XDECREF(sum);
            goto error;
        }
        Py_DECREF(sum);
    }
    /* step_warnings decides where a warning may be due (the bound cannot tell, or a strain is beyond) */
    if ((truth = PySequence_Contains(warned, lean_names[N_TABLE1])) < 0) goto error;
    if ((!truth && !(res[17] + margin * res[18] <= table1_hi)) || fabs(res[6]) > elastic_c || fabs(res[7]) > elastic_r) {
        o = PyObject_CallMethodObjArgs(slave, lean_names[N_LOG_WARNINGS], NULL);
        if (o == NULL) goto error;
        Py_CLEAR(o);
    }
    if (b->lean_counter != NULL) ++*b->lean_counter;
    *ok = 1;
    result = 1;
    goto done;
not_applicable:
    if (PyErr_Occurred()) PyErr_Clear();
    result = 0;
    goto done;
error:
    result = -1;
done:
    Py_XDECREF(o);
    Py_XDECREF(sd);
    Py_XDECREF(rd);
    Py_XDECREF(lean);
    Py_XDECREF(run);
    Py_XDECREF(spec);
    Py_XDECREF(history);
    Py_XDECREF(kept);
    Py_XDECREF(speed_obj);
    Py_XDECREF(z0);
    Py_XDECREF(z);
    Py_XDECREF(extra);
    Py_XDECREF(torque_mean);
    Py_XDECREF(tuple);
    Py_XDECREF(t_obj);
    Py_XDECREF(h_obj);
    Py_XDECREF(warned);
    return result;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Bridge *b = (Bridge *)c;
    PyGILState_STATE gil;
    PyObject *res;
    fmi2Status status;
    int ok;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!enter(b, "fmi2DoStep", &gil)) return fmi2Error;
    res = NULL;
    switch (linkage_lean_step(b, currentCommunicationPoint, communicationStepSize, &ok)) {
        case 1:
            res = ok ? Py_True : Py_False;
            Py_INCREF(res);
            break;
        case -1:
            b->last_successful_time = currentCommunicationPoint;
            return leave(b, gil, python_error(b, "fmi2DoStep"));
        default: break;
    }
    if (res == NULL) {
        PyObject *do_step = slave_method(b, METHOD_DO_STEP);
        PyObject *t = do_step != NULL ? PyFloat_FromDouble(currentCommunicationPoint) : NULL;
        PyObject *h = t != NULL ? PyFloat_FromDouble(communicationStepSize) : NULL;
        if (h != NULL) res = PyObject_CallFunctionObjArgs(do_step, t, h, NULL);
        Py_XDECREF(t);
        Py_XDECREF(h);
    }
    if (res == NULL) {
        b->last_successful_time = currentCommunicationPoint;
        return leave(b, gil, python_error(b, "fmi2DoStep"));
    }
    ok = PyObject_IsTrue(res);
    Py_DECREF(res);
    if (ok < 0) {
        b->last_successful_time = currentCommunicationPoint;
        return leave(b, gil, python_error(b, "fmi2DoStep"));
    }
    if (ok) {
        b->last_successful_time = currentCommunicationPoint + communicationStepSize;
        status = fmi2OK;
    } else {
        /* fmi2Terminated (fmi2GetBooleanStatus) only if the slave asks to end the run
           (slave.terminate_requested); a step it discarded and a smaller one may take leaves
           it false, so that a master retries instead of stopping */
        PyObject *flag = PyObject_GetAttrString(b->slave, "terminate_requested");
        b->terminated = flag != NULL && PyObject_IsTrue(flag) == 1;
        Py_XDECREF(flag);
        if (PyErr_Occurred()) PyErr_Clear();
        b->last_successful_time = currentCommunicationPoint;
        status = fmi2Discard;
    }
    return leave(b, gil, status);
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    emit((Bridge *)c, fmi2Error, "logStatusError", "fmi2CancelStep: doStep is never asynchronous here");
    return fmi2Error;
}

/* The fmi2Get*Status calls with nothing to report: fmi2Discard, and why. */
static fmi2Status no_status(fmi2Component c, const char *why)
{
    emit((Bridge *)c, fmi2Discard, "logStatusDiscard", why);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s, (void)value;
    return no_status(c, "fmi2GetStatus: no asynchronous doStep to report on");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Bridge *b = (Bridge *)c;
    if (b == NULL || value == NULL) return fmi2Error;
    if (s == fmi2LastSuccessfulTime) {
        *value = b->last_successful_time;
        return fmi2OK;
    }
    return no_status(c, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is available");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s, (void)value;
    return no_status(c, "fmi2GetIntegerStatus: no integer status");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    Bridge *b = (Bridge *)c;
    if (b == NULL || value == NULL) return fmi2Error;
    if (s == fmi2Terminated) {
        *value = b->terminated ? fmi2True : fmi2False;
        return fmi2OK;
    }
    return no_status(c, "fmi2GetBooleanStatus: only fmi2Terminated is available");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s, (void)value;
    return no_status(c, "fmi2GetStringStatus: no string status");
}
