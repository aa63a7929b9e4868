/*
 * fmi_host.c: a minimal FMI 2.0 co-simulation host in plain C (dlopen, no
 * Python linked), used by tests/test_native_host.py to run the FMUs as a C/C++
 * tool would, in a process started with an empty environment.
 *
 *   fmi_host CONFIG
 *
 * CONFIG lines (indices count the fmu lines from 0):
 *   fmu DIR ID GUID          an extracted FMU, its model identifier and the GUID to pass
 *   set I VR VALUE           a Real set before fmi2ExitInitializationMode
 *   connect I VR J VR        output VR of FMU I -> input VR of FMU J, exchanged before every step (Jacobi)
 *   output I VR              a Real printed after every step
 *   steps N H                N communication steps of H seconds from t = 0
 *   state K                  save every FMU's state after step K (also serialized and read back); after
 *                            step N restore it, run steps K+1..N again and check that the outputs repeat
 *   threads                  every doStep of a step in its own thread (FMU I on thread I)
 *
 * stdout: "step k t v..." per step, "rerun identical" after the state check, "done".
 * stderr: every logger message as "[status][category] text".
 * Exit status: 0 done, 2 bad config, 3 fmi2Instantiate returned NULL, 4 an FMI call failed,
 * 5 the rerun from the saved state differed.
 */
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *Comp;
typedef void (*LoggerFn)(void *, const char *, int, const char *, const char *, ...);
typedef struct {
    LoggerFn logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void *stepFinished;
    void *componentEnvironment;
} Callbacks;

typedef struct {
    char dir[2048], id[256], guid[256];
    void *lib;
    Comp c;
    void *(*instantiate)(const char *, int, const char *, const char *, const Callbacks *, int, int);
    void (*freeInstance)(Comp);
    int (*setupExperiment)(Comp, int, double, double, int, double);
    int (*enterInit)(Comp), (*exitInit)(Comp), (*terminate)(Comp);
    int (*setReal)(Comp, const unsigned *, size_t, const double *);
    int (*getReal)(Comp, const unsigned *, size_t, double *);
    int (*doStep)(Comp, double, double, int);
    int (*getState)(Comp, void **), (*setState)(Comp, void *), (*freeState)(Comp, void **);
    int (*stateSize)(Comp, void *, size_t *), (*serialize)(Comp, void *, char *, size_t);
    int (*deserialize)(Comp, const char *, size_t, void **);
    void *state;
    double t, h;
    int status;
} Fmu;

#define MAX 16
static Fmu fmus[MAX];
static int n_fmu;
static struct { int i; unsigned vr; double v; } sets[64];
static int n_set;
static struct { int i; unsigned vr; int j; unsigned vr2; } conns[64];
static int n_conn;
static struct { int i; unsigned vr; } outs[64];
static int n_out;
static int steps = 0, state_at = -1, threads = 0;
static double h = 0.0;

static void logger(void *env, const char *name, int status, const char *category, const char *message, ...)
{
    va_list ap;
    (void)env;
    fprintf(stderr, "[%d][%s][%s] ", status, category != NULL ? category : "", name != NULL ? name : "");
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fputc('\n', stderr);
}

static void *sym(Fmu *f, const char *name)
{
    void *p = dlsym(f->lib, name);
    if (p == NULL) {
        fprintf(stderr, "%s does not export %s\n", f->id, name);
        exit(2);
    }
    return p;
}

#define CHECK(call, what)                                                                         \
    do {                                                                                          \
        int s_ = (call);                                                                          \
        if (s_ > 1) {                                                                             \
            printf("%s failed with status %d\n", what, s_);                                       \
            exit(4);                                                                              \
        }                                                                                         \
    } while (0)

static void *step_thread(void *arg)
{
    Fmu *f = (Fmu *)arg;
    f->status = f->doStep(f->c, f->t, f->h, 1);
    return NULL;
}

/* Steps k0+1..k1; the outputs of each step into rows (n_out per step). */
static void run_steps(int k0, int k1, double *rows)
{
    int k, i, m;
    for (k = k0 + 1; k <= k1; k++) {
        double t = (k - 1) * h;
        for (m = 0; m < n_conn; m++) { /* Jacobi: every input from the outputs at t */
            double v;
            CHECK(fmus[conns[m].i].getReal(fmus[conns[m].i].c, &conns[m].vr, 1, &v), "fmi2GetReal");
            CHECK(fmus[conns[m].j].setReal(fmus[conns[m].j].c, &conns[m].vr2, 1, &v), "fmi2SetReal");
        }
        if (threads) {
            pthread_t th[MAX];
            for (i = 0; i < n_fmu; i++) {
                fmus[i].t = t;
                fmus[i].h = h;
                pthread_create(&th[i], NULL, step_thread, &fmus[i]);
            }
            for (i = 0; i < n_fmu; i++) pthread_join(th[i], NULL);
            for (i = 0; i < n_fmu; i++) CHECK(fmus[i].status, "fmi2DoStep");
        } else {
            for (i = 0; i < n_fmu; i++) CHECK(fmus[i].doStep(fmus[i].c, t, h, 1), "fmi2DoStep");
        }
        for (m = 0; m < n_out; m++)
            CHECK(fmus[outs[m].i].getReal(fmus[outs[m].i].c, &outs[m].vr, 1, &rows[(size_t)(k - 1) * n_out + m]),
                  "fmi2GetReal");
    }
}

int main(int argc, char **argv)
{
    FILE *cfg;
    char line[8192];
    Callbacks cb = {logger, calloc, free, NULL, NULL};
    double *rows, *again;
    int i, k, m;
    if (argc != 2 || (cfg = fopen(argv[1], "r")) == NULL) {
        fprintf(stderr, "usage: fmi_host CONFIG\n");
        return 2;
    }
    while (fgets(line, sizeof line, cfg) != NULL) {
        Fmu *f = &fmus[n_fmu];
        if (sscanf(line, "fmu %2047s %255s %255s", f->dir, f->id, f->guid) == 3 && n_fmu < MAX) n_fmu++;
        else if (sscanf(line, "set %d %u %lf", &sets[n_set].i, &sets[n_set].vr, &sets[n_set].v) == 3) n_set++;
        else if (sscanf(line, "connect %d %u %d %u", &conns[n_conn].i, &conns[n_conn].vr, &conns[n_conn].j,
                        &conns[n_conn].vr2) == 4) n_conn++;
        else if (sscanf(line, "output %d %u", &outs[n_out].i, &outs[n_out].vr) == 2) n_out++;
        else if (sscanf(line, "steps %d %lf", &steps, &h) == 2) {}
        else if (sscanf(line, "state %d", &state_at) == 1) {}
        else if (strncmp(line, "threads", 7) == 0) threads = 1;
    }
    fclose(cfg);
    if (n_fmu == 0 || steps <= 0 || h <= 0.0) return 2;

    for (i = 0; i < n_fmu; i++) {
        Fmu *f = &fmus[i];
        char path[8192], uri[8192];
        snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", f->dir, f->id);
        f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        if (f->lib == NULL) {
            printf("dlopen failed: %s\n", dlerror());
            return 2;
        }
        f->instantiate = sym(f, "fmi2Instantiate");
        f->freeInstance = sym(f, "fmi2FreeInstance");
        f->setupExperiment = sym(f, "fmi2SetupExperiment");
        f->enterInit = sym(f, "fmi2EnterInitializationMode");
        f->exitInit = sym(f, "fmi2ExitInitializationMode");
        f->terminate = sym(f, "fmi2Terminate");
        f->setReal = sym(f, "fmi2SetReal");
        f->getReal = sym(f, "fmi2GetReal");
        f->doStep = sym(f, "fmi2DoStep");
        f->getState = sym(f, "fmi2GetFMUstate");
        f->setState = sym(f, "fmi2SetFMUstate");
        f->freeState = sym(f, "fmi2FreeFMUstate");
        f->stateSize = sym(f, "fmi2SerializedFMUstateSize");
        f->serialize = sym(f, "fmi2SerializeFMUstate");
        f->deserialize = sym(f, "fmi2DeSerializeFMUstate");
        snprintf(uri, sizeof uri, "file://%s/resources", f->dir);
        f->c = f->instantiate(f->id, 1 /* fmi2CoSimulation */, f->guid, uri, &cb, 0, 0);
        if (f->c == NULL) {
            printf("fmi2Instantiate of %s returned NULL\n", f->id);
            return 3;
        }
        CHECK(f->setupExperiment(f->c, 0, 0.0, 0.0, 0, 0.0), "fmi2SetupExperiment");
        CHECK(f->enterInit(f->c), "fmi2EnterInitializationMode");
    }
    for (m = 0; m < n_set; m++)
        CHECK(fmus[sets[m].i].setReal(fmus[sets[m].i].c, &sets[m].vr, 1, &sets[m].v), "fmi2SetReal");
    for (i = 0; i < n_fmu; i++) CHECK(fmus[i].exitInit(fmus[i].c), "fmi2ExitInitializationMode");

    rows = (double *)calloc((size_t)steps * (n_out > 0 ? n_out : 1), sizeof *rows);
    again = (double *)calloc((size_t)steps * (n_out > 0 ? n_out : 1), sizeof *again);
    if (state_at >= 0 && state_at < steps) {
        run_steps(0, state_at, rows);
        for (i = 0; i < n_fmu; i++) { /* get, serialize, free, deserialize: the state read back */
            Fmu *f = &fmus[i];
            void *st = NULL;
            size_t size = 0;
            char *bytes;
            CHECK(f->getState(f->c, &st), "fmi2GetFMUstate");
            CHECK(f->stateSize(f->c, st, &size), "fmi2SerializedFMUstateSize");
            bytes = (char *)malloc(size);
            CHECK(f->serialize(f->c, st, bytes, size), "fmi2SerializeFMUstate");
            CHECK(f->freeState(f->c, &st), "fmi2FreeFMUstate");
            CHECK(f->deserialize(f->c, bytes, size, &f->state), "fmi2DeSerializeFMUstate");
            free(bytes);
        }
        run_steps(state_at, steps, rows);
    } else {
        run_steps(0, steps, rows);
    }
    for (k = 1; k <= steps; k++) {
        printf("step %d %.17g", k, k * h);
        for (m = 0; m < n_out; m++) printf(" %.17g", rows[(size_t)(k - 1) * n_out + m]);
        printf("\n");
    }
    if (state_at >= 0 && state_at < steps) {
        for (i = 0; i < n_fmu; i++) {
            CHECK(fmus[i].setState(fmus[i].c, fmus[i].state), "fmi2SetFMUstate");
            CHECK(fmus[i].freeState(fmus[i].c, &fmus[i].state), "fmi2FreeFMUstate");
        }
        run_steps(state_at, steps, again);
        if (memcmp(rows + (size_t)state_at * n_out, again + (size_t)state_at * n_out,
                   (size_t)(steps - state_at) * n_out * sizeof *rows) != 0) {
            printf("rerun differs\n");
            return 5;
        }
        printf("rerun identical\n");
    }
    for (i = 0; i < n_fmu; i++) {
        CHECK(fmus[i].terminate(fmus[i].c), "fmi2Terminate");
        fmus[i].freeInstance(fmus[i].c);
    }
    free(rows);
    free(again);
    printf("done\n");
    return 0;
}
