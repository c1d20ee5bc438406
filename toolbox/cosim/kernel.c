/* tics co-simulation stepping kernel: the whole fixed-step loop of a diagram in one call.
 *
 * The ordering rules are those of toolbox/cosim/diagram.py: Jacobi (at every communication
 * point every block's outputs are sampled once after its doStep, connections copy outputs
 * to inputs, and every block steps with its inputs held), Jacobi with the feedthrough
 * blocks' outputs refreshed after the exchange, and Gauss-Seidel over direct feedthrough
 * (the feedthrough blocks visited in topological order after the exchange).  The plan's
 * "visits" list holds the extra visits of the chosen rule.  The Python reference master
 * (toolbox/cosim/master_fmpy.py) does exactly the same, call by call.
 *
 * Signals live in two preallocated arrays: Y (every sampled output) and U (every held
 * input); a connection is a pair (Y slot, U slot) with an optional linear map u = a y + b.
 * Real, Integer and Boolean signals are doubles (Integer exactly, Boolean 0 / 1) and go
 * through the FMI call of their type.  FMUs (FMI 2 or FMI 3 co-simulation) are opened with
 * dlopen and driven through their function pointers; in-process filter blocks and sources
 * are evaluated here; model-spec blocks (discrete-time CasADi models) call their generated C
 * functions tics_f, tics_h and tics_x0 (CasADi's calling convention, one shared object per
 * block, work arrays sized by tics_*_work).  Nothing is allocated inside the loop.
 *
 * An FMU that ends the simulation (fmi2Discard, fmi3Discard or terminateSimulation) ends the
 * run: tics_run returns 2 with the reason in err and the last completed point in *done.
 *
 * Two threads (plan threads = 2): within a step every FMU's set-inputs / doStep /
 * get-outputs reads only the held inputs U and writes only its own Y slots, so the FMUs
 * are independent there and are split over two "lanes", the calling thread's and a worker
 * thread's.  The first calib_steps steps run on the calling thread alone, timing each
 * FMU; then a longest-processing-time split balances the two lanes.  Everything else
 * (sources, the exchange, the ordering's visits, the traces) stays on the calling thread
 * between the steps, so the calls each FMU sees, and their order, are those of one
 * thread, and the traces are the same bits.  Each lane stops at its first failure; of
 * the two, the one that comes first in the one-thread order is reported (its key), so
 * the error text and the last completed point are those of one thread too.  The threads
 * meet through counters (C11 atomics): the step posted, the step done, and who runs the
 * worker's lane (the worker, or the calling thread when the worker has not started it);
 * a waiting side spins with a pause instruction for at most spin_ns, then sleeps on a
 * condition variable, so that a loaded machine, where the other thread may not be
 * running, does not burn a core.  Window by window the run goes on one thread or two,
 * whichever is faster under the load (adapt_step).  See docs/cosim.md, "Speed".
 */
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"

enum { T_REAL, T_INT, T_BOOL, N_TYPES };

typedef struct {
    int n_fmu;
    const int *fmi;                /* 2 or 3 */
    const char *const *lib;        /* shared library of each FMU */
    const char *const *guid;       /* GUID (FMI 2) or instantiation token (FMI 3) */
    const char *const *name;       /* instance names */
    const char *const *resources;  /* resource location URI (FMI 2) or path (FMI 3) */
    const int *par_off;            /* n_fmu + 1 offsets into par_* */
    const unsigned *par_vr;
    const int *par_type;           /* T_REAL, T_INT or T_BOOL */
    const double *par_val;
    const int *in_off[N_TYPES];    /* per type: n_fmu + 1 offsets into in_vr / in_slot */
    const unsigned *in_vr[N_TYPES];
    const int *in_slot[N_TYPES];   /* U slot */
    const int *out_off[N_TYPES];   /* per type: outputs read (connected or traced) */
    const unsigned *out_vr[N_TYPES];
    const int *out_slot[N_TYPES];  /* Y slot */
    int n_ss;                      /* in-process SISO state-space blocks, output held */
    const int *ss_nx;
    const int *ss_mat_off;         /* per block: offset of A (nx*nx row-major), B, C, D, gain */
    const double *ss_mat;
    const int *ss_steady;
    const int *ss_io_off;          /* n_ss + 1 offsets into ss_in_slot / ss_out_slot */
    const int *ss_in_slot;
    const int *ss_out_slot;
    int n_src;                     /* source columns */
    const int *src_slot;           /* Y slot of each column */
    const double *src_val;         /* (n_steps + 1) x n_src, row-major */
    int n_conn;
    const int *conn_from;          /* Y slot */
    const int *conn_to;            /* U slot */
    const int *conn_map;           /* 1: u = a y + b, 0: u = y */
    const double *conn_a, *conn_b;
    int n_y, n_u;
    const double *u_start;         /* initial held inputs */
    int n_iter;                    /* initialization iterations */
    int n_trace;
    const int *trace_slot;         /* >= 0: Y slot, < 0: U slot -(s + 1) */
    const double *times;           /* n_steps + 1 communication points */
    const double *steps;           /* n_steps step sizes (the nanosecond grid:
                                      times[k + 1] - times[k]) */
    long n_steps;
    int n_fn;                      /* model-spec blocks (Mealy: y = h(x, u), x <- f(x, u)) */
    const char *const *fn_lib;     /* shared object with tics_f, tics_h (and tics_x0) */
    const char *const *fn_name;
    const int *fn_has_x0;
    const int *fn_x_off;           /* n_fn + 1 offsets into fn_x_start (states) */
    const double *fn_x_start;      /* states' start values (blocks without x0) */
    const int *fn_p_off;           /* n_fn + 1 offsets into fn_p */
    const double *fn_p;
    const int *fn_in_off;          /* n_fn + 1 offsets into fn_in_slot */
    const int *fn_in_slot;         /* U slot */
    const int *fn_out_off;         /* n_fn + 1 offsets into fn_out_slot */
    const int *fn_out_slot;        /* Y slot */
    int resolve;                   /* 0 Jacobi, 1 refresh, 2 Gauss-Seidel: copy after visit */
    int n_visit;                   /* feedthrough visits after each exchange */
    const int *visit_kind;         /* 0: FMU, 1: model-spec block */
    const int *visit_index;
    const int *visit_conn_off;     /* n_visit + 1 offsets into visit_conn */
    const int *visit_conn;         /* connections copied after the visit (Gauss-Seidel) */
    int threads;                   /* 1 or 2: lanes for the FMUs' work within a step */
    long calib_steps;              /* steps timed on one thread before the split */
    long spin_ns;                  /* longest spin of a waiting thread before it sleeps */
    const int *force_lane;         /* NULL: the timed split; else the lane of each FMU */
    int *lane_out;                 /* written: the lane of each FMU (n_fmu) */
    double *cost_out;              /* written: seconds per step of each FMU, timed */
    int *threads_out;              /* written: the threads the run used */
    long *two_thread_steps;        /* written: the steps run on two threads */
    int *ended_by;                 /* written: the FMU that ended the run (return 2), or -1 */
} tics_plan;

typedef struct {
    int fmi;
    void *lib;
    void *c;                       /* fmi2Component or fmi3Instance */
    int failed;                    /* 1: returned Error (only freed), 2: Fatal (untouched) */
    fmi2InstantiateTYPE *instantiate2;
    fmi2FreeInstanceTYPE *free2;
    fmi2SetupExperimentTYPE *setup2;
    fmi2EnterInitializationModeTYPE *enter2;
    fmi2ExitInitializationModeTYPE *exit2;
    fmi2TerminateTYPE *terminate2;
    fmi2SetRealTYPE *set_real2;
    fmi2SetIntegerTYPE *set_int2;
    fmi2SetBooleanTYPE *set_bool2;
    fmi2GetRealTYPE *get_real2;
    fmi2GetIntegerTYPE *get_int2;
    fmi2GetBooleanTYPE *get_bool2;
    fmi2DoStepTYPE *do_step2;
    fmi2GetBooleanStatusTYPE *bool_status2; /* optional */
    fmi3InstantiateCoSimulationTYPE *instantiate3;
    fmi3FreeInstanceTYPE *free3;
    fmi3EnterInitializationModeTYPE *enter3;
    fmi3ExitInitializationModeTYPE *exit3;
    fmi3TerminateTYPE *terminate3;
    fmi3SetFloat64TYPE *set_real3;
    fmi3SetInt32TYPE *set_int3;
    fmi3SetBooleanTYPE *set_bool3;
    fmi3GetFloat64TYPE *get_real3;
    fmi3GetInt32TYPE *get_int3;
    fmi3GetBooleanTYPE *get_bool3;
    fmi3DoStepTYPE *do_step3;
} fmu_t;

/* conversion buffers for one FMI call */
typedef struct {
    int *i;                        /* fmi2Integer, fmi3Int32, fmi2Boolean */
    bool *b;                       /* fmi3Boolean */
} io_buf;

/* last error logged by one FMU (each FMU has its own: the two threads never share one) */
typedef struct {
    char message[512];
} log_env;

static void logger2(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                    fmi2String category, fmi2String message, ...)
{
    log_env *e = (log_env *)env;
    (void)category;
    if (status < fmi2Discard || !e)
        return;
    va_list ap;
    char text[400];
    va_start(ap, message);
    vsnprintf(text, sizeof text, message, ap);
    va_end(ap);
    snprintf(e->message, sizeof e->message, "%s: %s", instance ? instance : "?", text);
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                    fmi3String message)
{
    log_env *e = (log_env *)env;
    (void)category;
    if (status < fmi3Discard || !e)
        return;
    snprintf(e->message, sizeof e->message, "%s", message ? message : "?");
}

static int fail(char *err, int errlen, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err, (size_t)errlen, fmt, ap);
    va_end(ap);
    return 1;
}

#define SYM(field, symbol)                                                              \
    do {                                                                                \
        *(void **)(&f->field) = dlsym(f->lib, symbol);                                  \
        if (!f->field)                                                                  \
            return fail(err, errlen, "%s: symbol %s missing in %s", p->name[i], symbol, \
                        p->lib[i]);                                                     \
    } while (0)

static int open_fmu2(const tics_plan *p, int i, fmu_t *f, fmi2CallbackFunctions *cb,
                     char *err, int errlen)
{
    SYM(instantiate2, "fmi2Instantiate");
    SYM(free2, "fmi2FreeInstance");
    SYM(setup2, "fmi2SetupExperiment");
    SYM(enter2, "fmi2EnterInitializationMode");
    SYM(exit2, "fmi2ExitInitializationMode");
    SYM(terminate2, "fmi2Terminate");
    SYM(set_real2, "fmi2SetReal");
    SYM(set_int2, "fmi2SetInteger");
    SYM(set_bool2, "fmi2SetBoolean");
    SYM(get_real2, "fmi2GetReal");
    SYM(get_int2, "fmi2GetInteger");
    SYM(get_bool2, "fmi2GetBoolean");
    SYM(do_step2, "fmi2DoStep");
    *(void **)(&f->bool_status2) = dlsym(f->lib, "fmi2GetBooleanStatus");
    f->c = f->instantiate2(p->name[i], fmi2CoSimulation, p->guid[i], p->resources[i], cb,
                           fmi2False, fmi2False);
    return f->c ? 0 : fail(err, errlen, "%s: fmi2Instantiate failed", p->name[i]);
}

static int open_fmu3(const tics_plan *p, int i, fmu_t *f, log_env *env, char *err,
                     int errlen)
{
    SYM(instantiate3, "fmi3InstantiateCoSimulation");
    SYM(free3, "fmi3FreeInstance");
    SYM(enter3, "fmi3EnterInitializationMode");
    SYM(exit3, "fmi3ExitInitializationMode");
    SYM(terminate3, "fmi3Terminate");
    SYM(set_real3, "fmi3SetFloat64");
    SYM(set_int3, "fmi3SetInt32");
    SYM(set_bool3, "fmi3SetBoolean");
    SYM(get_real3, "fmi3GetFloat64");
    SYM(get_int3, "fmi3GetInt32");
    SYM(get_bool3, "fmi3GetBoolean");
    SYM(do_step3, "fmi3DoStep");
    f->c = f->instantiate3(p->name[i], p->guid[i], p->resources[i], false, false, false,
                           false, NULL, 0, env, logger3, NULL);
    return f->c ? 0 : fail(err, errlen, "%s: fmi3InstantiateCoSimulation failed", p->name[i]);
}

static int open_fmu(const tics_plan *p, int i, fmu_t *f, fmi2CallbackFunctions *cb,
                    log_env *env, char *err, int errlen)
{
    f->fmi = p->fmi[i];
    f->lib = dlopen(p->lib[i], RTLD_NOW | RTLD_LOCAL);
    if (!f->lib)
        return fail(err, errlen, "%s: cannot load %s: %s", p->name[i], p->lib[i], dlerror());
    return f->fmi == 2 ? open_fmu2(p, i, f, cb, err, errlen)
                       : open_fmu3(p, i, f, env, err, errlen);
}

/* ---------------------------------------------------------------- FMI calls, both versions */
static int fmu_enter(fmu_t *f, double t0)
{
    if (f->fmi == 2) {
        int s = f->setup2(f->c, fmi2False, 0.0, t0, fmi2False, 0.0);
        if (s > fmi2Warning)
            return s;
        return f->enter2(f->c);
    }
    return f->enter3(f->c, false, 0.0, t0, false, 0.0);
}

static int fmu_exit(fmu_t *f)
{
    return f->fmi == 2 ? f->exit2(f->c) : f->exit3(f->c);
}

/* set n values of one type (as doubles) */
static int fmu_set(fmu_t *f, int type, const unsigned *vr, int n, const double *v, io_buf *buf)
{
    if (n == 0)
        return 0;
    if (type == T_REAL)
        return f->fmi == 2 ? f->set_real2(f->c, vr, (size_t)n, v)
                           : f->set_real3(f->c, vr, (size_t)n, v, (size_t)n);
    if (type == T_INT) {
        for (int j = 0; j < n; j++)
            buf->i[j] = (int)v[j];
        return f->fmi == 2 ? f->set_int2(f->c, vr, (size_t)n, buf->i)
                           : f->set_int3(f->c, vr, (size_t)n, buf->i, (size_t)n);
    }
    if (f->fmi == 2) {
        for (int j = 0; j < n; j++)
            buf->i[j] = v[j] != 0.0 ? fmi2True : fmi2False;
        return f->set_bool2(f->c, vr, (size_t)n, buf->i);
    }
    for (int j = 0; j < n; j++)
        buf->b[j] = v[j] != 0.0;
    return f->set_bool3(f->c, vr, (size_t)n, buf->b, (size_t)n);
}

/* get n values of one type into v (as doubles) */
static int fmu_get(fmu_t *f, int type, const unsigned *vr, int n, double *v, io_buf *buf)
{
    int s;
    if (n == 0)
        return 0;
    if (type == T_REAL)
        return f->fmi == 2 ? f->get_real2(f->c, vr, (size_t)n, v)
                           : f->get_real3(f->c, vr, (size_t)n, v, (size_t)n);
    if (type == T_INT) {
        s = f->fmi == 2 ? f->get_int2(f->c, vr, (size_t)n, buf->i)
                        : f->get_int3(f->c, vr, (size_t)n, buf->i, (size_t)n);
        for (int j = 0; j < n; j++)
            v[j] = (double)buf->i[j];
        return s;
    }
    if (f->fmi == 2) {
        s = f->get_bool2(f->c, vr, (size_t)n, buf->i);
        for (int j = 0; j < n; j++)
            v[j] = (double)buf->i[j];
        return s;
    }
    s = f->get_bool3(f->c, vr, (size_t)n, buf->b, (size_t)n);
    for (int j = 0; j < n; j++)
        v[j] = buf->b[j] ? 1.0 : 0.0;
    return s;
}

/* one step; *terminate is set when an FMI 3 FMU asks to end the simulation */
static int fmu_step(fmu_t *f, double t, double h, int *terminate)
{
    if (f->fmi == 2)
        return f->do_step2(f->c, t, h, fmi2True);
    bool event = false, term = false, early = false;
    double last = t;
    int s = f->do_step3(f->c, t, h, true, &event, &term, &early, &last);
    if (term)
        *terminate = 1;
    return s;
}

/* after Error only fmi*FreeInstance is allowed, after Fatal no call at all (FMI 2 2.1.3,
 * FMI 3 2.2.3): such an instance and its library are left as they are */
static void fmu_close(fmu_t *f)
{
    if (f->failed > 1)
        return;
    if (f->c) {
        if (f->fmi == 2) {
            if (!f->failed)
                f->terminate2(f->c);
            f->free2(f->c);
        } else {
            if (!f->failed)
                f->terminate3(f->c);
            f->free3(f->c);
        }
    }
    if (f->lib)
        dlclose(f->lib);
}

#define CHECK(call, what)                                                               \
    do {                                                                                \
        int s_ = (call);                                                                \
        if (s_ > fmi2Warning) {                                                         \
            fmu[i].failed = s_ == fmi2Fatal ? 2 : s_ == fmi2Error;                     \
            rc = fmu_failed(p, i, what, s_, t, env[i].message, err, errlen);           \
            goto done;                                                                  \
        }                                                                               \
    } while (0)

static int fmu_failed(const tics_plan *p, int i, const char *what, int status, double t,
                      const char *msg, char *err, int errlen)
{
    return fail(err, errlen, "%s: %s returned status %d at t = %.17g s%s%s", p->name[i], what,
                status, t, msg[0] ? ": " : "", msg);
}

/* ---------------------------------------------------------------- block actions */
static int push_fmu(const tics_plan *p, int i, fmu_t *f, const double *U, io_buf *buf,
                    double *vals)
{
    for (int type = 0; type < N_TYPES; type++) {
        int a = p->in_off[type][i], n = p->in_off[type][i + 1] - a;
        for (int j = 0; j < n; j++)
            vals[j] = U[p->in_slot[type][a + j]];
        int s = fmu_set(f, type, p->in_vr[type] + a, n, vals, buf);
        if (s > fmi2Warning)
            return s;
    }
    return 0;
}

static int read_fmu(const tics_plan *p, int i, fmu_t *f, double *Y, io_buf *buf, double *vals)
{
    for (int type = 0; type < N_TYPES; type++) {
        int a = p->out_off[type][i], n = p->out_off[type][i + 1] - a;
        int s = fmu_get(f, type, p->out_vr[type] + a, n, vals, buf);
        if (s > fmi2Warning)
            return s;
        for (int j = 0; j < n; j++)
            Y[p->out_slot[type][a + j]] = vals[j];
    }
    return 0;
}

static void copy(const tics_plan *p, int c, const double *Y, double *U)
{
    double y = Y[p->conn_from[c]];
    U[p->conn_to[c]] = p->conn_map[c] ? y * p->conn_a[c] + p->conn_b[c] : y;
}

static void copy_all(const tics_plan *p, const double *Y, double *U)
{
    for (int c = 0; c < p->n_conn; c++)
        copy(p, c, Y, U);
}

/* state-space block b: states x (nx per channel, channel-major), held outputs */
static void ss_init(const tics_plan *p, int b, const double *U, double *x, double *held)
{
    int nx = p->ss_nx[b];
    const double *m = p->ss_mat + p->ss_mat_off[b];
    const double *C = m + nx * nx + nx, *gain = C + nx + 1;
    double D = C[nx];
    for (int c = p->ss_io_off[b], k = 0; c < p->ss_io_off[b + 1]; c++, k++) {
        double u = U[p->ss_in_slot[c]];
        double *xc = x + (size_t)k * nx;
        if (!p->ss_steady[b]) {
            memset(xc, 0, (size_t)nx * sizeof(double));
            held[k] = 0.0;
            continue;
        }
        double y = 0.0;
        for (int j = 0; j < nx; j++) {
            xc[j] = gain[j] * u;
            y += C[j] * xc[j];
        }
        held[k] = y + D * u;
    }
}

static void ss_step(const tics_plan *p, int b, const double *U, double *x, double *held,
                    double *scratch)
{
    int nx = p->ss_nx[b];
    const double *A = p->ss_mat + p->ss_mat_off[b], *B = A + nx * nx, *C = B + nx;
    double D = C[nx];
    for (int c = p->ss_io_off[b], k = 0; c < p->ss_io_off[b + 1]; c++, k++) {
        double u = U[p->ss_in_slot[c]];
        double *xc = x + (size_t)k * nx;
        double y = 0.0;
        for (int j = 0; j < nx; j++)
            y += C[j] * xc[j];
        held[k] = y + D * u;
        for (int r = 0; r < nx; r++) {
            double s = 0.0;
            for (int j = 0; j < nx; j++)
                s += A[r * nx + j] * xc[j];
            scratch[r] = s + B[r] * u;
        }
        memcpy(xc, scratch, (size_t)nx * sizeof(double));
    }
}

static void ss_read(const tics_plan *p, int b, double *Y, const double *held)
{
    for (int c = p->ss_io_off[b], k = 0; c < p->ss_io_off[b + 1]; c++, k++)
        Y[p->ss_out_slot[c]] = held[k];
}

static void record(const tics_plan *p, const double *Y, const double *U, double *row)
{
    for (int j = 0; j < p->n_trace; j++) {
        int s = p->trace_slot[j];
        row[j] = s >= 0 ? Y[s] : U[-s - 1];
    }
}

/* ---------------------------------------------------------------- model-spec blocks */
typedef long long casadi_int_t; /* CasADi's default casadi_int */
typedef int casadi_fn(const double **arg, double **res, casadi_int_t *iw, double *w, int mem);
typedef int casadi_work_fn(casadi_int_t *sz_arg, casadi_int_t *sz_res, casadi_int_t *sz_iw,
                           casadi_int_t *sz_w);
typedef void casadi_ref_fn(void);

typedef struct {
    void *lib;
    casadi_fn *fn[3];              /* f, h, x0 (NULL without x0) */
    casadi_ref_fn *decref[3];
    int n_ref;                     /* functions whose incref was called */
    int nx, nu, ny;
    const double **arg;
    double **res;
    casadi_int_t *iw;
    double *w;
    double *x, *x_next, *u, *y;
    const double *p;
} spec_t;

static const char *const SPEC_FN[3] = {"tics_f", "tics_h", "tics_x0"};

static int open_spec(const tics_plan *p, int b, spec_t *s, char *err, int errlen)
{
    char sym[64];
    casadi_int_t sz[4], most[4] = {1, 1, 1, 1};
    s->lib = dlopen(p->fn_lib[b], RTLD_NOW | RTLD_LOCAL);
    if (!s->lib)
        return fail(err, errlen, "%s: cannot load %s: %s", p->fn_name[b], p->fn_lib[b],
                    dlerror());
    for (int k = 0; k < 2 + p->fn_has_x0[b]; k++) {
        casadi_work_fn *work;
        casadi_ref_fn *incref;
        *(void **)(&s->fn[k]) = dlsym(s->lib, SPEC_FN[k]);
        snprintf(sym, sizeof sym, "%s_work", SPEC_FN[k]);
        *(void **)(&work) = dlsym(s->lib, sym);
        snprintf(sym, sizeof sym, "%s_incref", SPEC_FN[k]);
        *(void **)(&incref) = dlsym(s->lib, sym);
        snprintf(sym, sizeof sym, "%s_decref", SPEC_FN[k]);
        *(void **)(&s->decref[k]) = dlsym(s->lib, sym);
        if (!s->fn[k] || !work || !incref || !s->decref[k])
            return fail(err, errlen, "%s: symbol %s (or its _work/_incref/_decref) missing in %s",
                        p->fn_name[b], SPEC_FN[k], p->fn_lib[b]);
        incref();
        s->n_ref = k + 1;
        if (work(&sz[0], &sz[1], &sz[2], &sz[3]))
            return fail(err, errlen, "%s: %s_work failed", p->fn_name[b], SPEC_FN[k]);
        for (int j = 0; j < 4; j++)
            if (sz[j] > most[j])
                most[j] = sz[j];
    }
    s->nx = p->fn_x_off[b + 1] - p->fn_x_off[b];
    s->nu = p->fn_in_off[b + 1] - p->fn_in_off[b];
    s->ny = p->fn_out_off[b + 1] - p->fn_out_off[b];
    s->arg = calloc((size_t)most[0], sizeof *s->arg);
    s->res = calloc((size_t)most[1], sizeof *s->res);
    s->iw = calloc((size_t)most[2], sizeof *s->iw);
    s->w = calloc((size_t)most[3], sizeof *s->w);
    s->x = calloc(2 * (size_t)s->nx + (size_t)s->nu + (size_t)s->ny + 1, sizeof(double));
    if (!s->arg || !s->res || !s->iw || !s->w || !s->x)
        return fail(err, errlen, "out of memory");
    s->x_next = s->x + s->nx;
    s->u = s->x_next + s->nx;
    s->y = s->u + s->nu;
    s->p = p->fn_p + p->fn_p_off[b];
    return 0;
}

static void close_spec(spec_t *s)
{
    for (int k = 0; k < s->n_ref; k++)
        s->decref[k]();
    free(s->arg);
    free(s->res);
    free(s->iw);
    free(s->w);
    free(s->x);
    if (s->lib)
        dlclose(s->lib);
}

/* gather the held inputs, then one CasADi call: out = fn(x, u, p) or x0(u, p) */
static int spec_call(const tics_plan *p, int b, spec_t *s, int k, const double *U, double *out)
{
    for (int j = 0, a = p->fn_in_off[b]; j < s->nu; j++)
        s->u[j] = U[p->fn_in_slot[a + j]];
    const double **arg = s->arg;
    if (k == 2) {
        arg[0] = s->u;
        arg[1] = s->p;
    } else {
        arg[0] = s->x;
        arg[1] = s->u;
        arg[2] = s->p;
    }
    s->res[0] = out;
    return s->fn[k](arg, s->res, s->iw, s->w, 0);
}

/* the reference master's SpecBlock: initial state (x0(u, p) or the start values) */
static int spec_init(const tics_plan *p, int b, spec_t *s, const double *U)
{
    if (p->fn_has_x0[b])
        return spec_call(p, b, s, 2, U, s->x);
    memcpy(s->x, p->fn_x_start + p->fn_x_off[b], (size_t)s->nx * sizeof(double));
    return 0;
}

static int spec_step(const tics_plan *p, int b, spec_t *s, const double *U)
{
    if (spec_call(p, b, s, 0, U, s->x_next))
        return 1;
    memcpy(s->x, s->x_next, (size_t)s->nx * sizeof(double));
    return 0;
}

/* outputs y = h(x, u) with the inputs held now, into their Y slots */
static int spec_read(const tics_plan *p, int b, spec_t *s, const double *U, double *Y)
{
    if (spec_call(p, b, s, 1, U, s->y))
        return 1;
    for (int j = 0, a = p->fn_out_off[b]; j < s->ny; j++)
        Y[p->fn_out_slot[a + j]] = s->y[j];
    return 0;
}

#define CHECK_SPEC(call, what)                                                          \
    do {                                                                                \
        if (call) {                                                                     \
            rc = fail(err, errlen, "%s: evaluation of %s failed at t = %.17g s",        \
                      p->fn_name[b], what, t);                                          \
            goto done;                                                                  \
        }                                                                               \
    } while (0)

/* why an FMU ended the run: its log message, and fmi2Terminated when it says so */
/* the reason an FMU gives for ending the run (its last message, else what it did); which
 * FMU it was goes to plan->ended_by, so the caller never parses this text */
static void stop_reason(fmu_t *f, const char *msg, int discarded, char *err, int errlen)
{
    fmi2Boolean terminated = fmi2False;
    if (f->fmi == 2 && f->bool_status2)
        f->bool_status2(f->c, fmi2Terminated, &terminated);
    const char *what = discarded ? "the FMU discarded the step" : "terminateSimulation";
    snprintf(err, (size_t)errlen, "%s%s", msg[0] ? msg : what,
             terminated ? " (fmi2Terminated)" : "");
}

/* ---------------------------------------------------------------- lanes: one step's FMU work */

/* A failure's place in the one-thread order of a step: every FMU's set-inputs and doStep
 * (by index), the model-spec blocks' state updates, every FMU's get-outputs, the model-spec
 * blocks' outputs.  Of two lanes' failures the smaller key is the one a single thread
 * meets first. */
enum { PH_FMU_STEP, PH_SPEC_STEP, PH_FMU_READ, PH_SPEC_READ };
#define KEY_NONE (-1L)

typedef struct {
    int n;                         /* FMUs of this lane, in index order */
    int *idx;
    int blocks;                    /* 1: also the state-space and model-spec blocks */
    double *vals;                  /* scratch of one FMI call (max_io) */
    io_buf buf;
    long key;                      /* first failure of the last step, KEY_NONE */
    int rc;                        /* its return code: 1 error, 2 the FMU ended the run */
    int stop;                      /* lowest FMU index asking to end the run, -1 */
    int ended;                     /* with rc 2: the FMU that discarded the step */
    char err[1024];
} lane_t;

/* what the lanes share: the plan, the instances and the signal arrays */
typedef struct {
    const tics_plan *p;
    fmu_t *fmu;
    spec_t *spec;
    log_env *env;
    double *Y, *U, *ssx, *held, *scratch;
    const int *ss_x_off;
    long k;                        /* the step the worker runs (set before go is posted) */
    double *cost;                  /* NULL, or seconds accumulated per FMU (calibration) */
    double cost_blocks;
    lane_t lane[3];                /* the calling thread's share, the worker's, all (solo) */
    /* the meeting of the two threads */
    atomic_int go, taken, ack, quit, sleepers;
    pthread_mutex_t mutex;
    pthread_cond_t cond;
} run_t;

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static long lane_key(const run_t *r, int phase, int index)
{
    return (long)phase * (r->p->n_fmu + r->p->n_fn + 1) + index;
}

static void lane_fmu_failed(run_t *r, lane_t *L, int phase, int i, const char *what, int s,
                            double t)
{
    r->fmu[i].failed = s == fmi2Fatal ? 2 : s == fmi2Error;
    L->rc = fmu_failed(r->p, i, what, s, t, r->env[i].message, L->err, sizeof L->err);
    L->key = lane_key(r, phase, i);
}

static void lane_spec_failed(run_t *r, lane_t *L, int phase, int b, const char *what, double t)
{
    L->rc = fail(L->err, sizeof L->err, "%s: evaluation of %s failed at t = %.17g s",
                 r->p->fn_name[b], what, t);
    L->key = lane_key(r, phase, b);
}

/* the calibration's clock: read only while the FMUs' costs are being timed */
static inline double tic(const run_t *r)
{
    return r->cost ? now_s() : 0.0;
}

/* adds the time since t_start to FMU i's cost (i < 0: the in-process blocks') */
static inline void toc(run_t *r, int i, double t_start)
{
    if (r->cost)
        *(i < 0 ? &r->cost_blocks : &r->cost[i]) += now_s() - t_start;
}

/* step k of one lane's FMUs (and blocks), in the one-thread order; stops at the first
 * failure, which it leaves in L */
static void lane_step(run_t *r, lane_t *L, long k)
{
    const tics_plan *p = r->p;
    double t = p->times[k], h = p->steps[k], t_start;
    int terminate = 0;
    L->key = KEY_NONE;
    L->stop = -1;
    for (int j = 0; j < L->n; j++) {
        int i = L->idx[j];
        t_start = tic(r);
        int s = push_fmu(p, i, &r->fmu[i], r->U, &L->buf, L->vals);
        if (s > fmi2Warning) {
            lane_fmu_failed(r, L, PH_FMU_STEP, i, "setting inputs", s, t);
            return;
        }
        s = fmu_step(&r->fmu[i], t, h, &terminate);
        if (s == fmi2Discard) {
            stop_reason(&r->fmu[i], r->env[i].message, 1, L->err, sizeof L->err);
            L->ended = i;
            L->rc = 2;
            L->key = lane_key(r, PH_FMU_STEP, i);
            return;
        }
        if (s > fmi2Warning) {
            lane_fmu_failed(r, L, PH_FMU_STEP, i, "doStep", s, t);
            return;
        }
        if (terminate && L->stop < 0)
            L->stop = i;
        toc(r, i, t_start);
    }
    if (L->blocks) {
        t_start = tic(r);
        for (int b = 0; b < p->n_ss; b++)
            ss_step(p, b, r->U, r->ssx + r->ss_x_off[b], r->held + p->ss_io_off[b], r->scratch);
        for (int b = 0; b < p->n_fn; b++)
            if (spec_step(p, b, &r->spec[b], r->U)) {
                lane_spec_failed(r, L, PH_SPEC_STEP, b, "the state update", t);
                return;
            }
        toc(r, -1, t_start);
    }
    t = p->times[k + 1];
    for (int j = 0; j < L->n; j++) {
        int i = L->idx[j];
        t_start = tic(r);
        int s = read_fmu(p, i, &r->fmu[i], r->Y, &L->buf, L->vals);
        if (s > fmi2Warning) {
            lane_fmu_failed(r, L, PH_FMU_READ, i, "getting outputs", s, t);
            return;
        }
        toc(r, i, t_start);
    }
    if (L->blocks) {
        t_start = tic(r);
        for (int b = 0; b < p->n_ss; b++)
            ss_read(p, b, r->Y, r->held + p->ss_io_off[b]);
        for (int b = 0; b < p->n_fn; b++)
            if (spec_read(p, b, &r->spec[b], r->U, r->Y)) {
                lane_spec_failed(r, L, PH_SPEC_READ, b, "the outputs", t);
                return;
            }
        toc(r, -1, t_start);
    }
}

/* ---------------------------------------------------------------- the two threads' meeting */
static inline void cpu_pause(void)
{
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#elif defined(__aarch64__)
    __asm__ __volatile__("yield");
#endif
}

/* wait until *word differs from old: spin (pausing) for at most spin_ns, then sleep */
static int wait_change(run_t *r, atomic_int *word, int old)
{
    int v = atomic_load_explicit(word, memory_order_acquire);
    if (v != old)
        return v;
    double until = now_s() + 1e-9 * (double)r->p->spin_ns;
    for (unsigned n = 1; r->p->spin_ns > 0; n++) {
        cpu_pause();
        v = atomic_load_explicit(word, memory_order_acquire);
        if (v != old)
            return v;
        if (n % 64 == 0 && now_s() > until)
            break;
    }
    /* a poster stores the word, then reads sleepers (both sequentially consistent): it
     * either sees this sleeper and wakes it under the mutex, or the word is seen here */
    pthread_mutex_lock(&r->mutex);
    atomic_fetch_add(&r->sleepers, 1);
    while ((v = atomic_load(word)) == old)
        pthread_cond_wait(&r->cond, &r->mutex);
    atomic_fetch_sub(&r->sleepers, 1);
    pthread_mutex_unlock(&r->mutex);
    return v;
}

static void post(run_t *r, atomic_int *word, int v)
{
    atomic_store(word, v);
    if (atomic_load(&r->sleepers) > 0) {
        pthread_mutex_lock(&r->mutex);
        pthread_cond_broadcast(&r->cond);
        pthread_mutex_unlock(&r->mutex);
    }
}

/* Posted steps are numbered 1, 2, ..., SEQ_WRAP, 1, ...  Lane 1 of a posted step is run
 * by whichever thread first moves `taken` from the number before to the step's: the worker
 * when it is running, else the calling thread once its own lane is done, so a step never
 * waits for a worker that has no core. */
#define SEQ_WRAP 0x3fffffff

static int seq_after(int v) { return v % SEQ_WRAP + 1; }
static int seq_before(int v) { return v == 1 ? SEQ_WRAP : v - 1; }

static int claim(run_t *r, int seq)
{
    int expected = seq_before(seq);
    return atomic_compare_exchange_strong(&r->taken, &expected, seq);
}

/* the worker: lane 1 of each posted step it claims, until quit */
static void *worker(void *arg)
{
    run_t *r = arg;
    int seen = SEQ_WRAP;
    for (;;) {
        seen = wait_change(r, &r->go, seen);
        if (atomic_load(&r->quit))
            return NULL;
        if (claim(r, seen)) {
            lane_step(r, &r->lane[1], r->k);
            post(r, &r->ack, seen);
        }
    }
}

/* the longest-processing-time split of the FMUs by their timed cost (or the plan's):
 * heaviest first, each to the lane with less work so far (ties: fewer FMUs); lane 0 (the
 * calling thread) starts with the in-process blocks' cost */
static void split_lanes(run_t *r)
{
    const tics_plan *p = r->p;
    int n = p->n_fmu, *lane_of = p->lane_out;
    double load[2] = {r->cost_blocks, 0.0};
    int count[2] = {0, 0};
    int *order = r->lane[1].idx;   /* scratch until the lanes are filled */
    for (int i = 0; i < n; i++)
        order[i] = i;
    for (int a = 1; a < n; a++)    /* insertion sort by decreasing cost, stable */
        for (int b = a; b > 0 && r->cost[order[b]] > r->cost[order[b - 1]]; b--) {
            int tmp = order[b];
            order[b] = order[b - 1];
            order[b - 1] = tmp;
        }
    for (int a = 0; a < n; a++) {
        int i = order[a];
        int l = p->force_lane ? p->force_lane[i] != 0
                : load[1] < load[0] || (load[1] == load[0] && count[1] < count[0]);
        lane_of[i] = l;
        load[l] += r->cost[i];
        count[l]++;
    }
    for (int l = 0; l < 2; l++) {
        r->lane[l].n = 0;
        for (int i = 0; i < n; i++)
            if (lane_of[i] == l)
                r->lane[l].idx[r->lane[l].n++] = i;
    }
}

/* step k of every FMU and block: on one thread, or on both lanes; the failure a single
 * thread meets first (NULL: none), and the lowest FMU index asking to end the run */
static lane_t *step_all(run_t *r, long k, int parallel, int *stop)
{
    lane_t *first = NULL;
    if (!parallel) {
        lane_t *solo = &r->lane[2];
        lane_step(r, solo, k);
        *stop = solo->stop;
        return solo->key != KEY_NONE ? solo : NULL;
    }
    /* every earlier step's lane 1 is done: ack changes next when the worker ends this one */
    int before = atomic_load_explicit(&r->ack, memory_order_relaxed);
    int seq = seq_after(atomic_load_explicit(&r->go, memory_order_relaxed));
    r->k = k;
    post(r, &r->go, seq);
    lane_step(r, &r->lane[0], k);
    if (claim(r, seq))
        lane_step(r, &r->lane[1], k);
    else
        wait_change(r, &r->ack, before);
    *stop = -1;
    for (int l = 0; l < 2; l++) {
        lane_t *L = &r->lane[l];
        if (L->key != KEY_NONE && (!first || L->key < first->key))
            first = L;
        if (L->stop >= 0 && (*stop < 0 || L->stop < *stop))
            *stop = L->stop;
    }
    return first;
}

/* One thread or two, window by window.  Where the worker gets no core, the calling
 * thread runs both lanes (see claim), but still pays for waking it; then one thread is
 * faster.  Each window of ADAPT_WINDOW steps is timed and the next runs in the mode with
 * the lower time per step (each mode's latest window).  The other mode is tried again
 * after `every` windows, an interval that doubles (up to PROBE_MAX) each time the trial
 * loses.  A trial ends early, lost, when it runs at TRIAL_FAR times the other mode's time
 * per step or slower (checked every PROBE_CHECK steps), or at TRIAL_MARGIN times after
 * TRIAL_MIN steps.  The first window after the calibration runs on one thread, the
 * second tries two.  The choice moves where the FMUs run, never what they compute. */
enum { ADAPT_WINDOW = 512, PROBE_MIN = 4, PROBE_MAX = 256, PROBE_CHECK = 16, TRIAL_MIN = 32 };
#define TRIAL_MARGIN 1.5
#define TRIAL_FAR 3.0

typedef struct {
    int on;                        /* 0: the mode stays (a forced split: two threads) */
    int mode;                      /* 0: one thread, 1: two */
    int trial;                     /* 1: this window tries the mode */
    int count, every;              /* windows since the last trial, trial interval */
    long steps;                    /* steps of this window so far */
    double per_step[2];            /* latest window's seconds per step, per mode */
    double start;                  /* the window's start */
} adapt_t;

static void adapt_start(adapt_t *a, int on)
{
    /* two threads' time unknown (0): tried after the first window */
    *a = (adapt_t){.on = on, .mode = !on, .every = PROBE_MIN, .start = now_s()};
}

/* after each step: at the end of a window (or of a lost trial), the next window's mode */
static void adapt_step(adapt_t *a)
{
    if (!a->on || (++a->steps < ADAPT_WINDOW && !(a->trial && a->steps % PROBE_CHECK == 0)))
        return;
    double now = now_s(), spent = now - a->start;
    double other = a->per_step[!a->mode] * (double)a->steps;
    if (a->steps < ADAPT_WINDOW && spent <= TRIAL_FAR * other &&
        (a->steps < TRIAL_MIN || spent <= TRIAL_MARGIN * other))
        return;                    /* a trial not (yet) clearly slower than the other mode */
    a->per_step[a->mode] = spent / (double)a->steps;
    a->start = now;
    a->steps = 0;
    int best = a->per_step[1] < a->per_step[0];
    if (a->trial) {
        a->every = best == a->mode ? PROBE_MIN : 2 * a->every > PROBE_MAX ? PROBE_MAX
                                                                           : 2 * a->every;
        a->trial = 0;
        a->mode = best;
        a->count = 0;
    } else if (best != a->mode || ++a->count >= a->every) {
        a->mode = !a->mode;
        a->trial = 1;
        a->count = 0;
    }
}

/* ---------------------------------------------------------------- the run */
int tics_run(const tics_plan *p, double *trace, long *done_steps, char *err, int errlen)
{
    int rc = 0, i = 0, stop = -1, started = 0;
    double t = p->times[0];
    adapt_t adapt = {.mode = 0};
    pthread_t thread;
    run_t *r = calloc(1, sizeof *r);
    fmu_t *fmu = calloc((size_t)p->n_fmu + 1, sizeof *fmu);
    spec_t *spec = calloc((size_t)p->n_fn + 1, sizeof *spec);
    log_env *env = calloc((size_t)p->n_fmu + 1, sizeof *env);
    fmi2CallbackFunctions *cb = calloc((size_t)p->n_fmu + 1, sizeof *cb);
    double *Y = calloc((size_t)p->n_y + 1, sizeof(double));
    double *U = calloc((size_t)p->n_u + 1, sizeof(double));
    double *cost = calloc((size_t)p->n_fmu + 1, sizeof(double));
    int max_io = 1, max_x = 1, n_ss_x = 1, n_ss_ch = 1;
    *done_steps = 0;
    *p->threads_out = 1;
    *p->two_thread_steps = 0;
    *p->ended_by = -1;
    for (int k = 0; k < p->n_fmu; k++)
        for (int type = 0; type < N_TYPES; type++) {
            int sizes[2] = {p->in_off[type][k + 1] - p->in_off[type][k],
                            p->out_off[type][k + 1] - p->out_off[type][k]};
            for (int j = 0; j < 2; j++)
                if (sizes[j] > max_io)
                    max_io = sizes[j];
        }
    int *ss_x_off = calloc((size_t)p->n_ss + 1, sizeof(int));
    for (int b = 0; b < p->n_ss && ss_x_off; b++) {
        int nch = p->ss_io_off[b + 1] - p->ss_io_off[b];
        ss_x_off[b + 1] = ss_x_off[b] + p->ss_nx[b] * nch;
        if (p->ss_nx[b] > max_x)
            max_x = p->ss_nx[b];
    }
    if (p->n_ss > 0 && ss_x_off) {
        n_ss_x = ss_x_off[p->n_ss] + 1;
        n_ss_ch = p->ss_io_off[p->n_ss] + 1;
    }
    double *vals = calloc(2 * (size_t)max_io, sizeof(double));
    int *lane_idx = calloc(3 * (size_t)p->n_fmu + 3, sizeof(int));
    io_buf buf = {calloc(2 * (size_t)max_io, sizeof(int)), calloc(2 * (size_t)max_io,
                                                                 sizeof(bool))};
    double *ssx = calloc((size_t)n_ss_x, sizeof(double));
    double *held = calloc((size_t)n_ss_ch, sizeof(double));
    double *scratch = calloc((size_t)max_x, sizeof(double));
    if (!r || !fmu || !spec || !env || !cb || !Y || !U || !cost || !ss_x_off || !vals ||
        !lane_idx || !buf.i || !buf.b || !ssx || !held || !scratch) {
        rc = fail(err, errlen, "out of memory");
        goto done;
    }
    *r = (run_t){.p = p, .fmu = fmu, .spec = spec, .env = env, .Y = Y, .U = U, .ssx = ssx,
                 .held = held, .scratch = scratch, .ss_x_off = ss_x_off, .go = SEQ_WRAP,
                 .taken = SEQ_WRAP};
    /* the solo lane (every FMU and the blocks: the one-thread kernel) shares the calling
     * thread's scratch with lane 0; the worker has its own */
    for (int l = 0; l < 3; l++) {
        size_t scr = l == 1 ? (size_t)max_io : 0;
        r->lane[l] = (lane_t){.idx = lane_idx + (size_t)l * ((size_t)p->n_fmu + 1),
                              .vals = vals + scr, .buf = {buf.i + scr, buf.b + scr},
                              .blocks = l != 1, .stop = -1, .key = KEY_NONE};
    }
    r->lane[2].n = p->n_fmu;
    for (int k = 0; k < p->n_fmu; k++) {
        r->lane[2].idx[k] = k;
        p->lane_out[k] = 0;
        cb[k] = (fmi2CallbackFunctions){logger2, calloc, free, NULL, &env[k]};
    }
    memcpy(U, p->u_start, (size_t)p->n_u * sizeof(double));
    for (int b = 0; b < p->n_fn; b++) {
        if (open_spec(p, b, &spec[b], err, errlen)) {
            rc = 1;
            goto done;
        }
    }

    /* instantiate, set up, parameters */
    for (i = 0; i < p->n_fmu; i++) {
        if (open_fmu(p, i, &fmu[i], &cb[i], &env[i], err, errlen)) {
            rc = 1;
            goto done;
        }
        fmu_t *f = &fmu[i];
        CHECK(fmu_enter(f, p->times[0]), "entering initialization mode");
        for (int j = p->par_off[i]; j < p->par_off[i + 1]; j++)
            CHECK(fmu_set(f, p->par_type[j], &p->par_vr[j], 1, &p->par_val[j], &buf),
                  "setting a parameter");
    }
    /* initialization mode: set inputs, read outputs, transfer; once per block */
    for (int it = 0; it < p->n_iter; it++) {
        for (i = 0; i < p->n_fmu; i++) {
            CHECK(push_fmu(p, i, &fmu[i], U, &buf, vals), "setting inputs");
            CHECK(read_fmu(p, i, &fmu[i], Y, &buf, vals), "getting outputs");
        }
        for (int b = 0; b < p->n_ss; b++) {
            ss_init(p, b, U, ssx + ss_x_off[b], held + p->ss_io_off[b]);
            ss_read(p, b, Y, held + p->ss_io_off[b]);
        }
        for (int b = 0; b < p->n_fn; b++) {
            CHECK_SPEC(spec_init(p, b, &spec[b], U), "the initial state");
            CHECK_SPEC(spec_read(p, b, &spec[b], U, Y), "the outputs");
        }
        for (int j = 0; j < p->n_src; j++)
            Y[p->src_slot[j]] = p->src_val[j];
        copy_all(p, Y, U);
    }
    for (i = 0; i < p->n_fmu; i++) {
        CHECK(fmu_exit(&fmu[i]), "exiting initialization mode");
        CHECK(read_fmu(p, i, &fmu[i], Y, &buf, vals), "getting outputs");
    }
    for (int b = 0; b < p->n_ss; b++)
        ss_read(p, b, Y, held + p->ss_io_off[b]);
    for (int b = 0; b < p->n_fn; b++)
        CHECK_SPEC(spec_read(p, b, &spec[b], U, Y), "the outputs");
    for (int j = 0; j < p->n_src; j++)
        Y[p->src_slot[j]] = p->src_val[j];
    if (p->resolve)
        copy_all(p, Y, U);

    /* the worker thread, started before the loop (nothing is allocated inside it) when
     * the run is longer than the calibration; it sleeps until the first parallel step */
    if (p->threads == 2 && p->n_fmu >= 2 && p->n_steps > p->calib_steps) {
        pthread_mutex_init(&r->mutex, NULL);
        pthread_cond_init(&r->cond, NULL);
        started = pthread_create(&thread, NULL, worker, r) == 0 ? 1 : -1;
        if (started < 0) {
            pthread_mutex_destroy(&r->mutex);
            pthread_cond_destroy(&r->cond);
        }
        r->cost = started > 0 ? cost : NULL;
    }
    for (long k = -1; k < p->n_steps; k++) {
        if (k >= 0) {
            /* the fixed-step loop: step k from times[k] */
            lane_t *failed = step_all(r, k, adapt.mode, &stop);
            if (failed) {
                snprintf(err, (size_t)errlen, "%s", failed->err);
                rc = failed->rc;
                if (rc == 2)
                    *p->ended_by = failed->ended;
                goto done;
            }
            *p->two_thread_steps += adapt.mode;
            if (r->cost && k + 1 >= p->calib_steps) {
                /* the calibration is over: split, then one thread or two by the times */
                for (int j = 0; j < p->n_fmu; j++)
                    p->cost_out[j] = cost[j] / (double)(k + 1);
                split_lanes(r);
                r->cost = NULL;
                *p->threads_out = 2;
                adapt_start(&adapt, !p->force_lane);
            } else {
                adapt_step(&adapt);
            }
            t = p->times[k + 1];
            const double *src = p->src_val + (size_t)(k + 1) * (size_t)p->n_src;
            for (int j = 0; j < p->n_src; j++)
                Y[p->src_slot[j]] = src[j];
            copy_all(p, Y, U);
        }
        /* the ordering's extra visits of the feedthrough blocks */
        for (int v = 0; v < p->n_visit; v++) {
            int b = p->visit_index[v];
            if (p->visit_kind[v] == 0) {
                i = b;
                CHECK(push_fmu(p, i, &fmu[i], U, &buf, vals), "setting inputs");
                CHECK(read_fmu(p, i, &fmu[i], Y, &buf, vals), "getting outputs");
            } else {
                CHECK_SPEC(spec_read(p, b, &spec[b], U, Y), "the outputs");
            }
            for (int c = p->visit_conn_off[v]; c < p->visit_conn_off[v + 1]; c++)
                copy(p, p->visit_conn[c], Y, U);
        }
        record(p, Y, U, trace + (size_t)(k + 1) * (size_t)p->n_trace);
        *done_steps = k + 1;
        if (stop >= 0) {
            stop_reason(&fmu[stop], env[stop].message, 0, err, errlen);
            *p->ended_by = stop;
            rc = 2;
            goto done;
        }
    }

done:
    if (started > 0) {
        atomic_store(&r->quit, 1);
        post(r, &r->go, seq_after(atomic_load(&r->go)));
        pthread_join(thread, NULL);
        pthread_mutex_destroy(&r->mutex);
        pthread_cond_destroy(&r->cond);
    }
    if (fmu)
        for (int j = 0; j < p->n_fmu; j++)
            fmu_close(&fmu[j]);
    if (spec)
        for (int b = 0; b < p->n_fn; b++)
            close_spec(&spec[b]);
    free(r);
    free(fmu);
    free(spec);
    free(env);
    free(cb);
    free(Y);
    free(U);
    free(cost);
    free(ss_x_off);
    free(vals);
    free(lane_idx);
    free(buf.i);
    free(buf.b);
    free(ssx);
    free(held);
    free(scratch);
    return rc;
}
