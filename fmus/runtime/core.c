/* tics FMU runtime core: state machine, fixed-step integration, random numbers, input delay,
 * parameter checks and FMU state.  See runtime.h. */
#include "runtime.h"

#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ------------------------------------------------------------------ logging and modes */
static const char *mode_name(int mode)
{
    switch (mode) {
    case RT_INSTANTIATED: return "Instantiated";
    case RT_INIT: return "InitializationMode";
    case RT_STEP: return "StepMode";
    case RT_TERMINATED: return "Terminated";
    case RT_FAILED: return "Error";
    default: return "unknown";
    }
}

void rt_logf(rt_instance *inst, int status, const char *fmt, ...)
{
    char message[512];
    va_list ap;
    /* errors are always reported: a caller that gets an error status must be able to
     * learn why, whether or not it asked for debug logging */
    if (!inst->log || (status != RT_ERROR && !inst->logging_on))
        return;
    va_start(ap, fmt);
    vsnprintf(message, sizeof message, fmt, ap);
    va_end(ap);
    /* FMI 2 loggers treat the message as a printf format */
    for (char *c = message; *c; c++)
        if (*c == '%')
            *c = ' ';
    inst->log(inst, status, status == RT_ERROR ? "logStatusError" : "logAll", message);
}

int rt_refused(rt_instance *inst, const char *function)
{
    rt_logf(inst, RT_ERROR, "%s: not allowed in %s", function, mode_name(inst->dyn.mode));
    return 0;
}

int rt_unknown_vr(rt_instance *inst, const char *what, unsigned vr)
{
    rt_logf(inst, RT_ERROR, "unknown or wrong-typed value reference %u for %s access", vr, what);
    return RT_ERROR;
}

/* ------------------------------------------------------------------ random numbers */
/* xoshiro256** (Blackman and Vigna, 2018), seeded through splitmix64 */
static uint64_t splitmix64(uint64_t *s)
{
    uint64_t z = (*s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

static uint64_t next_u64(uint64_t *s)
{
    uint64_t result = rotl(s[1] * 5, 7) * 9, t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    return result;
}

static void seed_rng(uint64_t *s, uint64_t seed)
{
    for (int i = 0; i < 4; i++)
        s[i] = splitmix64(&seed);
}

/* standard normal by Box-Muller; uniform in (0, 1] keeps the log finite */
static double next_normal(uint64_t *s)
{
    double u1 = ((double)(next_u64(s) >> 11) + 1.0) * 0x1.0p-53;
    double u2 = (double)(next_u64(s) >> 11) * 0x1.0p-53;
    return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}

static void draw_noise(rt_instance *inst)
{
    const rt_model *m = inst->model;
    if (m->nw == 0)
        return;
    /* whether a sample can matter depends on the parameters only: asked once per version */
    if (inst->noise_version != inst->p_version) {
        inst->noise_on = !m->noise_active || m->noise_active(inst);
        inst->noise_version = inst->p_version;
    }
    if (!inst->noise_on)
        return;
    for (int i = 0; i < inst->model->nw; i++)
        inst->w[i] = next_normal(inst->dyn.rng);
}

/* ------------------------------------------------------------------ life cycle */
static char *copy_string(const char *s)
{
    size_t n = strlen(s) + 1;
    char *out = malloc(n);
    if (out)
        memcpy(out, s, n);
    return out;
}

static size_t n_hist(const rt_model *m) { return m->p_delay >= 0 ? RT_HISTORY : 0; }

/* The one piece of process-wide state: the list of live instances, so that a second
 * fmi2FreeInstance / fmi3FreeInstance of the same pointer is refused instead of freeing
 * memory twice.  A spin lock keeps it consistent when instances live in several threads. */
static rt_instance *live_instances;
#if defined(__GNUC__)
static char live_lock;
static void lock_live(void) { while (__atomic_test_and_set(&live_lock, __ATOMIC_ACQUIRE)) {} }
static void unlock_live(void) { __atomic_clear(&live_lock, __ATOMIC_RELEASE); }
#else
static void lock_live(void) {}
static void unlock_live(void) {}
#endif

static void register_live(rt_instance *inst)
{
    lock_live();
    inst->next_live = live_instances;
    live_instances = inst;
    unlock_live();
}

int rt_release(rt_instance *inst)
{
    int found = 0;
    lock_live();
    for (rt_instance **p = &live_instances; *p; p = &(*p)->next_live) {
        if (*p == inst) {
            *p = inst->next_live;
            found = 1;
            break;
        }
    }
    unlock_live();
    return found;
}

rt_instance *rt_new(const rt_model *m, const char *name, rt_log_fn log, void *api,
                    int logging_on)
{
    rt_instance *inst = calloc(1, sizeof *inst);
    if (!inst)
        return NULL;
    inst->model = m;
    inst->log = log;
    inst->api = api;
    inst->logging_on = logging_on;
    inst->name = copy_string(name ? name : "");
    inst->n_block = (size_t)(m->nx + m->nu + m->np + m->ny + m->nw) + n_hist(m) * (1 + m->nu);
    inst->block = calloc(inst->n_block + 1, sizeof(double));
    inst->ueff = calloc((size_t)m->nu + 1, sizeof(double));
    inst->rk = calloc(5 * (size_t)m->nx + 1, sizeof(double));
    inst->arg = calloc(m->sz_arg + 1, sizeof(double *));
    inst->res = calloc(m->sz_res + 1, sizeof(double *));
    inst->iw = calloc(m->sz_iw + 1, sizeof(long long));
    inst->wk = calloc(m->sz_w + 1, sizeof(double));
    if (!inst->name || !inst->block || !inst->ueff || !inst->rk || !inst->arg || !inst->res ||
        !inst->iw || !inst->wk) {
        rt_free(inst);
        return NULL;
    }
    double *b = inst->block;
    inst->x = b; b += m->nx;
    inst->u = b; b += m->nu;
    inst->p = b; b += m->np;
    inst->y = b; b += m->ny;
    inst->w = b; b += m->nw;
    inst->hist_t = b; b += n_hist(m);
    inst->hist_u = b;
    if (m->init_work)
        m->init_work(inst);
    rt_reset(inst);
    inst->magic = RT_INSTANCE_MAGIC;
    register_live(inst);
    return inst;
}

void rt_free(rt_instance *inst)
{
    if (!inst)
        return;
    inst->magic = 0;
    free(inst->name);
    free(inst->block);
    free(inst->ueff);
    free(inst->rk);
    free(inst->arg);
    free(inst->res);
    free(inst->iw);
    free(inst->wk);
    free(inst);
}

void rt_reset(rt_instance *inst)
{
    const rt_model *m = inst->model;
    memset(&inst->dyn, 0, sizeof inst->dyn);
    memset(inst->block, 0, inst->n_block * sizeof(double));
    memcpy(inst->x, m->x_start, (size_t)m->nx * sizeof(double));
    memcpy(inst->u, m->u_start, (size_t)m->nu * sizeof(double));
    memcpy(inst->p, m->p_start, (size_t)m->np * sizeof(double));
    inst->p_version++;
    inst->dyn.mode = RT_INSTANTIATED;
}

int rt_setup(rt_instance *inst, double t_start)
{
    if (!isfinite(t_start)) {
        rt_logf(inst, RT_ERROR, "start time must be finite");
        return RT_ERROR;
    }
    inst->dyn.t_start = inst->dyn.t_base = inst->dyn.t = t_start;
    return RT_OK;
}

int rt_enter_init(rt_instance *inst)
{
    inst->dyn.mode = RT_INIT;
    inst->dyn.outputs_valid = 0;
    return RT_OK;
}

/* ------------------------------------------------------------------ input delay */
/* The model sees every input delayed by p[p_delay] seconds: linear interpolation in the
 * history of (t_k, u_k) recorded at each communication point, the current inputs being the
 * newest sample.  Before the first sample the first value is held. */
/* The inputs the model sees: inst->u itself without delay (no copy), else the delayed
 * inputs in inst->ueff; NULL on error (logged). */
static const double *effective_input(rt_instance *inst)
{
    const rt_model *m = inst->model;
    int nu = m->nu;
    double d = m->p_delay >= 0 ? inst->p[m->p_delay] : 0.0;
    const double *u = inst->u;
    double *ueff = inst->ueff;
    if (d == 0.0)
        return u;
    double tq = inst->dyn.t - d, t_new = inst->dyn.t;
    const double *u_new = u;
    int n = inst->dyn.hist_n;
    for (int j = 0; j < n; j++) {
        int slot = (inst->dyn.hist_head - 1 - j + 2 * RT_HISTORY) % RT_HISTORY;
        double t_old = inst->hist_t[slot];
        const double *u_old = inst->hist_u + (size_t)slot * nu;
        if (tq >= t_old) {
            /* a delay that is a whole number of steps lands exactly on a sample */
            double span = t_new - t_old;
            double a = span > 0 ? (tq - t_old) / span : 1.0;
            if (fabs(a) < 1e-9) a = 0.0;
            if (fabs(a - 1.0) < 1e-9) a = 1.0;
            for (int i = 0; i < nu; i++)
                ueff[i] = (1.0 - a) * u_old[i] + a * u_new[i];
            return ueff;
        }
        t_new = t_old;
        u_new = u_old;
    }
    if (n == RT_HISTORY) {
        rt_logf(inst, RT_ERROR, "delay %g s is longer than the %d kept input samples",
                d, RT_HISTORY - 1);
        return NULL;
    }
    memcpy(ueff, u_new, (size_t)nu * sizeof(double));
    return ueff;
}

static void push_history(rt_instance *inst)
{
    const rt_model *m = inst->model;
    /* without a delay nothing reads the history; the delay is a parameter, fixed in step
     * mode (the only mode that pushes), so a history skipped now is never wanted later */
    if (m->p_delay < 0 || inst->p[m->p_delay] == 0.0)
        return;
    int slot = inst->dyn.hist_head;
    inst->hist_t[slot] = inst->dyn.t;
    memcpy(inst->hist_u + (size_t)slot * m->nu, inst->u, (size_t)m->nu * sizeof(double));
    inst->dyn.hist_head = (slot + 1) % RT_HISTORY;
    if (inst->dyn.hist_n < RT_HISTORY)
        inst->dyn.hist_n++;
}

/* ------------------------------------------------------------------ initialization */
/* Every v[i] finite: x * 0.0 is +-0 for a finite x and NaN for an infinity or a NaN, and
 * a sum of zeros is a zero, so one test at the end instead of one per element */
static inline int all_finite(const double *v, int n)
{
    double z0 = 0.0, z1 = 0.0;
    int i = 0;
    for (; i + 1 < n; i += 2) {
        z0 += v[i] * 0.0;
        z1 += v[i + 1] * 0.0;
    }
    if (i < n)
        z0 += v[i] * 0.0;
    return z0 + z1 == 0.0;
}

static int check_parameter_values(rt_instance *inst, const double *p)
{
    const rt_model *m = inst->model;
    for (int i = 0; i < m->np; i++) {
        const rt_param_info *pi = &m->params[i];
        double v = p[i];
        if (!isfinite(v)) {
            rt_logf(inst, RT_ERROR, "parameter %s = %g: expected a finite value", pi->name, v);
            return RT_ERROR;
        }
        if (pi->has_min && v < pi->min) {
            rt_logf(inst, RT_ERROR, "parameter %s = %.10g is below its minimum %.10g",
                    pi->name, v, pi->min);
            return RT_ERROR;
        }
        if (pi->has_max && v > pi->max) {
            rt_logf(inst, RT_ERROR, "parameter %s = %.10g is above its maximum %.10g",
                    pi->name, v, pi->max);
            return RT_ERROR;
        }
        if (pi->n_choices > 0) {
            int ok = 0;
            for (int c = 0; c < pi->n_choices; c++)
                ok |= v == pi->choices[c];
            if (!ok) {
                char list[128] = "";
                for (int c = 0; c < pi->n_choices; c++) {
                    size_t len = strlen(list);
                    snprintf(list + len, sizeof list - len, c ? ", %g" : "%g", pi->choices[c]);
                }
                rt_logf(inst, RT_ERROR, "parameter %s = %g: expected one of %s", pi->name, v,
                        list);
                return RT_ERROR;
            }
        }
    }
    return RT_OK;
}

static int check_parameters(rt_instance *inst)
{
    return check_parameter_values(inst, inst->p);
}

static int initial_state(rt_instance *inst)
{
    const rt_model *m = inst->model;
    if (!m->has_x0)
        return RT_OK;
    const double *u = effective_input(inst);
    if (!u)
        return RT_ERROR;
    if (m->x0(inst, u, inst->x) != 0) {
        rt_logf(inst, RT_ERROR, "evaluation of the initial state failed");
        return RT_ERROR;
    }
    return RT_OK;
}

static int compute_outputs(rt_instance *inst)
{
    const rt_model *m = inst->model;
    if (inst->dyn.outputs_valid)
        return RT_OK;
    const double *u = effective_input(inst);
    if (!u)
        return RT_ERROR;
    if (m->h(inst, inst->x, u, inst->dyn.h, inst->y) != 0) {
        rt_logf(inst, RT_ERROR, "evaluation of the outputs failed");
        return RT_ERROR;
    }
    inst->dyn.outputs_valid = 1;
    return RT_OK;
}

int rt_exit_init(rt_instance *inst)
{
    const rt_model *m = inst->model;
    if (check_parameters(inst) != RT_OK || initial_state(inst) != RT_OK)
        goto fail;
    if (m->p_seed >= 0)
        seed_rng(inst->dyn.rng, (uint64_t)(int64_t)inst->p[m->p_seed]);
    draw_noise(inst);
    inst->dyn.outputs_valid = 0;
    if (!all_finite(inst->x, m->nx) || compute_outputs(inst) != RT_OK ||
        !all_finite(inst->y, m->ny)) {
        rt_logf(inst, RT_ERROR, "state or outputs are not finite at initialization: "
                "check the parameters");
        goto fail;
    }
    inst->dyn.mode = RT_STEP;
    return RT_OK;
fail:
    inst->dyn.mode = RT_FAILED;
    return RT_ERROR;
}

/* ------------------------------------------------------------------ stepping */
/* max(a, |v|) ignoring a NaN v, as fmax does for a finite a, without the libm call */
static double max_with(double a, double v)
{
    v = fabs(v);
    return v > a ? v : a;
}

static double max_abs(const double *v, int n)
{
    double a = 0.0;
    for (int i = 0; i < n; i++)
        a = max_with(a, v[i]);
    return a;
}

/* Divergence of explicit RK4 on a too-stiff model.  For x' = J x the stage differences
 * give k2 - k1 = (dt/2) J k1 and k3 - k2 = (dt/2) J (k2 - k1), so
 * 2 |k3 - k2| / |k2 - k1| estimates dt |lambda| of the mode that dominates the step.  A
 * substep counts as unstable when that estimate exceeds RK4's stability limit and the
 * derivative at least doubled since the previous substep; RT_UNSTABLE_SUBSTEPS in a row
 * (a growth by 2^12 or more) is reported as divergence instead of returning a huge state
 * with status OK.  Stable runs never double their derivative twelve substeps running. */
static int unstable_substep(rt_instance *inst, const double *k1, const double *k2,
                            const double *k3, int nx)
{
    double rate = max_abs(k1, nx), d21 = 0.0, d32 = 0.0;
    int grew = rate > 0.0 && rate >= 2.0 * inst->dyn.last_rate && inst->dyn.last_rate > 0.0;
    /* the stage differences only matter when the derivative grew (rarely) */
    for (int i = 0; grew && i < nx; i++) {
        d21 = max_with(d21, k2[i] - k1[i]);
        d32 = max_with(d32, k3[i] - k2[i]);
    }
    int stiff = d21 > 0.0 && 2.0 * d32 > RT_RK4_LIMIT * d21;
    inst->dyn.last_rate = isfinite(rate) ? rate : 0.0;
    inst->dyn.unstable_substeps = grew && stiff ? inst->dyn.unstable_substeps + 1 : 0;
    return inst->dyn.unstable_substeps >= RT_UNSTABLE_SUBSTEPS;
}

static int diverged(rt_instance *inst, double dt, long nsub)
{
    rt_logf(inst, RT_ERROR, "doStep: RK4 diverges at t = %g: the substep %g s is too long for "
            "the fastest mode of this model; increase n_substeps (now %ld) or shorten the "
            "communication step", inst->dyn.t, dt, nsub);
    return RT_ERROR;
}

/* Explicit RK4 with nsub substeps. A model's generated substep does the four stages in
 * one function; f evaluated stage by stage is the general path (and the fallback). */
static int rk4(rt_instance *inst, double h, const double *u)
{
    const rt_model *m = inst->model;
    int nx = m->nx;
    double nsub_value = m->p_substeps >= 0 ? inst->p[m->p_substeps] : 1.0;
    if (!(nsub_value >= 1.0 && nsub_value <= 1e9)) {
        rt_logf(inst, RT_ERROR, "doStep: n_substeps = %g: expected a count >= 1", nsub_value);
        return RT_ERROR;
    }
    long nsub = (long)nsub_value;
    double dt = h / (double)nsub;
    double *k1 = inst->rk, *k2 = k1 + nx, *k3 = k2 + nx, *k4 = k3 + nx, *xs = k4 + nx;
    double *x = inst->x;
    for (long s = 0; s < nsub; s++) {
        int fused = m->substep ? m->substep(inst, x, u, dt, k1, xs) : -1;
        if (fused > 0) {
            rt_logf(inst, RT_ERROR, "evaluation of the derivatives failed");
            return RT_ERROR;
        }
        if (fused == 0) {
            if (unstable_substep(inst, k1, k2, k3, nx))
                return diverged(inst, dt, nsub);
            memcpy(x, xs, (size_t)nx * sizeof(double));
            continue;
        }
        int err = m->f(inst, x, u, dt, k1);
        for (int i = 0; i < nx; i++) xs[i] = x[i] + 0.5 * dt * k1[i];
        err |= m->f(inst, xs, u, dt, k2);
        for (int i = 0; i < nx; i++) xs[i] = x[i] + 0.5 * dt * k2[i];
        err |= m->f(inst, xs, u, dt, k3);
        for (int i = 0; i < nx; i++) xs[i] = x[i] + dt * k3[i];
        err |= m->f(inst, xs, u, dt, k4);
        if (err) {
            rt_logf(inst, RT_ERROR, "evaluation of the derivatives failed");
            return RT_ERROR;
        }
        if (unstable_substep(inst, k1, k2, k3, nx))
            return diverged(inst, dt, nsub);
        for (int i = 0; i < nx; i++)
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    return RT_OK;
}

int rt_do_step(rt_instance *inst, double t, double h)
{
    const rt_model *m = inst->model;
    double at = fabs(inst->dyn.t), tol = 1e-9 * (at > 1.0 ? at : 1.0); /* fmax, no NaN */
    if (!(h > 0.0) || !isfinite(h)) {
        rt_logf(inst, RT_ERROR, "doStep: communication step size %g: expected > 0", h);
        return RT_ERROR;
    }
    if (fabs(t - inst->dyn.t) > tol) {
        rt_logf(inst, RT_ERROR, "doStep: communication point %.17g differs from the FMU time "
                "%.17g", t, inst->dyn.t);
        return RT_ERROR;
    }
    const double *u = effective_input(inst);
    if (!u)
        goto fail;
    if (m->continuous) {
        if (rk4(inst, h, u) != RT_OK)
            goto fail;
    } else {
        /* discrete models use the RK scratch for x_next; f gets the same dt as the h that
         * produced this sample's outputs (the previous step size, 0 at the first sample) */
        double *next = inst->rk;
        if (m->f(inst, inst->x, u, inst->dyn.h, next) != 0) {
            rt_logf(inst, RT_ERROR, "evaluation of the state update failed");
            goto fail;
        }
        if (m->nx > 0)
            memcpy(inst->x, next, (size_t)m->nx * sizeof(double));
    }
    if (!all_finite(inst->x, m->nx)) {
        rt_logf(inst, RT_ERROR, "doStep: the state became non-finite at t = %g", t);
        goto fail;
    }
    push_history(inst);
    /* time is t_base + k*h, never a running sum of steps */
    if (h == inst->dyn.h) {
        inst->dyn.k++;
    } else {
        inst->dyn.t_base = inst->dyn.t;
        inst->dyn.h = h;
        inst->dyn.k = 1;
    }
    inst->dyn.t = inst->dyn.t_base + (double)inst->dyn.k * h;
    draw_noise(inst);
    inst->dyn.outputs_valid = 0;
    return RT_OK;
fail:
    inst->dyn.mode = RT_FAILED;
    return RT_ERROR;
}

int rt_terminate(rt_instance *inst)
{
    inst->dyn.mode = RT_TERMINATED;
    return RT_OK;
}

/* ------------------------------------------------------------------ variable access */
int rt_set_parameter(rt_instance *inst, int index, double value, const char *name)
{
    if (!(inst->dyn.mode & (RT_INSTANTIATED | RT_INIT))) {
        rt_logf(inst, RT_ERROR, "parameter %s can only be set before the end of "
                "initialization (now in %s)", name, mode_name(inst->dyn.mode));
        return RT_ERROR;
    }
    inst->p[index] = value;
    inst->p_version++;
    inst->dyn.outputs_valid = 0;
    return RT_OK;
}

int rt_set_input(rt_instance *inst, int index, double value)
{
    if (!isfinite(value)) {
        rt_logf(inst, RT_ERROR, "input %d = %g: expected a finite value", index, value);
        return RT_ERROR;
    }
    if (!(inst->dyn.mode & (RT_INSTANTIATED | RT_INIT | RT_STEP))) {
        rt_logf(inst, RT_ERROR, "inputs cannot be set in %s", mode_name(inst->dyn.mode));
        return RT_ERROR;
    }
    inst->u[index] = value;
    inst->dyn.outputs_valid = 0;
    return RT_OK;
}

int rt_get_output(rt_instance *inst, int index, double *value)
{
    if (inst->dyn.mode & (RT_INIT | RT_INSTANTIATED)) {
        /* during initialization the outputs follow the provisional initial state */
        if (initial_state(inst) != RT_OK)
            return RT_ERROR;
        inst->dyn.outputs_valid = 0;
    }
    if (compute_outputs(inst) != RT_OK)
        return RT_ERROR;
    *value = inst->y[index];
    return RT_OK;
}

/* the variable named by vr if it has this type, else NULL */
static inline const rt_var *variable(const rt_instance *inst, unsigned vr, int type)
{
    const rt_model *m = inst->model;
    if (vr >= m->n_vars)
        return NULL;
    const rt_var *v = &m->vars[vr];
    return v->kind != RT_NONE && v->type == type ? v : NULL;
}

static int integer_output(rt_instance *inst, int index, int *value)
{
    double v;
    if (rt_get_output(inst, index, &v) != RT_OK)
        return RT_ERROR;
    if (!(v >= INT_MIN && v <= INT_MAX)) {
        rt_logf(inst, RT_ERROR, "integer output %d = %g does not fit a 32-bit integer",
                index, v);
        return RT_ERROR;
    }
    *value = (int)lround(v);
    return RT_OK;
}

static inline int get_real(rt_instance *inst, unsigned vr, double *value)
{
    const rt_var *v = variable(inst, vr, RT_REAL);
    /* the common case first: an output already computed for this step */
    if (v && v->kind == RT_OUTPUT && inst->dyn.outputs_valid && inst->dyn.mode == RT_STEP) {
        *value = inst->y[v->index];
        return RT_OK;
    }
    if (!v)
        return rt_unknown_vr(inst, "Real get", vr);
    switch (v->kind) {
    case RT_TIME: *value = inst->dyn.t; return RT_OK;
    case RT_INPUT: *value = inst->u[v->index]; return RT_OK;
    case RT_OUTPUT: return rt_get_output(inst, v->index, value);
    default: *value = inst->p[v->index]; return RT_OK;
    }
}

/* Every settable Real is an input or a parameter of a physical model: a NaN or an
 * infinity has no meaning there (an encoder would turn a NaN position into count 0), so
 * it is refused, for every model, before the value is stored. */
static inline int set_real(rt_instance *inst, unsigned vr, double value)
{
    const rt_var *v = variable(inst, vr, RT_REAL);
    if (!isfinite(value)) {
        const rt_model *m = inst->model;
        if (vr < m->n_vars && m->vars[vr].kind == RT_PARAMETER)
            rt_logf(inst, RT_ERROR, "parameter %s = %g: expected a finite value",
                    m->params[m->vars[vr].index].name, value);
        else
            rt_logf(inst, RT_ERROR, "input with value reference %u = %g: expected a finite "
                    "value", vr, value);
        return RT_ERROR;
    }
    if (v && v->kind == RT_INPUT) {
        /* rt_set_input's checks: the value is finite (above), the mode allows it */
        if (!(inst->dyn.mode & (RT_INSTANTIATED | RT_INIT | RT_STEP)))
            return rt_set_input(inst, v->index, value);
        inst->u[v->index] = value;
        inst->dyn.outputs_valid = 0;
        return RT_OK;
    }
    if (v && v->kind == RT_PARAMETER)
        return rt_set_parameter(inst, v->index, value, inst->model->params[v->index].name);
    return rt_unknown_vr(inst, "Real set", vr);
}

static inline int get_integer(rt_instance *inst, unsigned vr, int *value)
{
    const rt_var *v = variable(inst, vr, RT_INTEGER);
    if (!v)
        return rt_unknown_vr(inst, "Integer get", vr);
    if (v->kind == RT_OUTPUT)
        return integer_output(inst, v->index, value);
    *value = (int)inst->p[v->index];
    return RT_OK;
}

static inline int set_integer(rt_instance *inst, unsigned vr, int value)
{
    const rt_var *v = variable(inst, vr, RT_INTEGER);
    if (!v || v->kind == RT_OUTPUT)
        return rt_unknown_vr(inst, "Integer set", vr);
    return rt_set_parameter(inst, v->index, (double)value, inst->model->params[v->index].name);
}

int rt_get_integer(rt_instance *inst, unsigned vr, int *value)
{
    return get_integer(inst, vr, value);
}

int rt_set_integer(rt_instance *inst, unsigned vr, int value)
{
    return set_integer(inst, vr, value);
}

int rt_get_reals(rt_instance *inst, const unsigned *vr, size_t n, double *values)
{
    const rt_model *m = inst->model;
    size_t i = 0;
    /* the common case inline: Real outputs in step mode, computed once before the first
     * (as get_real would at the first of them); anything else goes through get_real */
    if (inst->dyn.mode == RT_STEP) {
        /* locals: a store of a double could otherwise alias the table's bytes */
        const rt_var *vars = m->vars;
        unsigned n_vars = m->n_vars;
        const double *y = inst->y;
        int valid = inst->dyn.outputs_valid;
        for (; i < n; i++) {
            unsigned r = vr[i];
            if (r >= n_vars)
                break;
            rt_var v = vars[r];
            if (v.kind != RT_OUTPUT || v.type != RT_REAL)
                break;
            if (!valid) {
                if (compute_outputs(inst) != RT_OK)
                    return RT_ERROR;
                valid = 1;
            }
            values[i] = y[v.index];
        }
    }
    for (; i < n; i++)
        if (get_real(inst, vr[i], &values[i]) != RT_OK)
            return RT_ERROR;
    return RT_OK;
}

/* A finite double: its exponent field is not all ones (no libm call, no FP compare) */
static inline int finite_bits(double v)
{
    uint64_t bits;
    memcpy(&bits, &v, sizeof bits);
    return (bits & 0x7ff0000000000000ull) != 0x7ff0000000000000ull;
}

int rt_set_reals(rt_instance *inst, const unsigned *vr, size_t n, const double *values)
{
    const rt_model *m = inst->model;
    /* the common case inline: finite Real inputs in a mode that takes inputs; anything
     * else goes through set_real, which does the same checks and logs what failed */
    if (!(inst->dyn.mode & (RT_INSTANTIATED | RT_INIT | RT_STEP)))
        goto general;
    /* locals: a store of a double could otherwise alias the table's bytes */
    const rt_var *vars = m->vars;
    unsigned n_vars = m->n_vars;
    double *u = inst->u;
    size_t i = 0;
    for (; i < n; i++) {
        unsigned r = vr[i];
        if (r >= n_vars)
            break;
        rt_var v = vars[r];
        double value = values[i];
        if (v.kind != RT_INPUT || v.type != RT_REAL || !finite_bits(value))
            break;
        u[v.index] = value;
    }
    if (i > 0)
        inst->dyn.outputs_valid = 0;
    if (i == n)
        return RT_OK;
    vr += i;
    values += i;
    n -= i;
general:
    for (size_t j = 0; j < n; j++)
        if (set_real(inst, vr[j], values[j]) != RT_OK)
            return RT_ERROR;
    return RT_OK;
}

int rt_get_integers(rt_instance *inst, const unsigned *vr, size_t n, int *values)
{
    for (size_t i = 0; i < n; i++)
        if (get_integer(inst, vr[i], &values[i]) != RT_OK)
            return RT_ERROR;
    return RT_OK;
}

int rt_set_integers(rt_instance *inst, const unsigned *vr, size_t n, const int *values)
{
    for (size_t i = 0; i < n; i++)
        if (set_integer(inst, vr[i], values[i]) != RT_OK)
            return RT_ERROR;
    return RT_OK;
}

/* ------------------------------------------------------------------ FMU state */
rt_state *rt_state_new(rt_instance *inst)
{
    rt_state *s = malloc(sizeof *s + inst->n_block * sizeof(double));
    if (s)
        s->n_block = inst->n_block;
    return s;
}

/* A state is only ever produced by this runtime, but it reaches us through a pointer or
 * bytes the importer hands back: every header field that indexes memory is checked, so a
 * damaged or crafted state is refused instead of crashing the next doStep. */
static int header_ok(const rt_instance *inst, const rt_dyn_header *d)
{
    const int modes = RT_INSTANTIATED | RT_INIT | RT_STEP | RT_TERMINATED | RT_FAILED;
    int hist = (int)n_hist(inst->model);
    if (d->mode <= 0 || (d->mode & ~modes) != 0 || (d->mode & (d->mode - 1)) != 0)
        return 0;
    if (d->outputs_valid != 0 && d->outputs_valid != 1)
        return 0;
    if (d->hist_n < 0 || d->hist_n > hist || d->hist_head < 0 ||
        d->hist_head >= (hist > 0 ? hist : 1))
        return 0;
    if (d->unstable_substeps < 0 || d->unstable_substeps > RT_UNSTABLE_SUBSTEPS)
        return 0;
    if (!isfinite(d->t_start) || !isfinite(d->t_base) || !isfinite(d->t) || !isfinite(d->h) ||
        d->h < 0 || !(d->last_rate >= 0))
        return 0;
    return 1;
}

int rt_state_fits(rt_instance *inst, const rt_state *s, const char *function)
{
    if (s->n_block != inst->n_block) {
        rt_logf(inst, RT_ERROR, "%s: the FMU state belongs to a different model", function);
        return 0;
    }
    return 1;
}

void rt_state_save(rt_instance *inst, rt_state *s)
{
    s->dyn = inst->dyn;
    memcpy(s->block, inst->block, inst->n_block * sizeof(double));
}

int rt_state_load(rt_instance *inst, const rt_state *s)
{
    if (s->n_block != inst->n_block) {
        rt_logf(inst, RT_ERROR, "FMU state belongs to a different model");
        return RT_ERROR;
    }
    if (!header_ok(inst, &s->dyn)) {
        rt_logf(inst, RT_ERROR, "FMU state is damaged (inconsistent header)");
        return RT_ERROR;
    }
    /* a state past initialization skips the checks of exitInitializationMode: repeat them */
    const rt_model *m = inst->model;
    if ((s->dyn.mode & (RT_STEP | RT_TERMINATED | RT_FAILED)) &&
        check_parameter_values(inst, s->block + m->nx + m->nu) != RT_OK) {
        rt_logf(inst, RT_ERROR, "FMU state is damaged (parameters out of range)");
        return RT_ERROR;
    }
    inst->dyn = s->dyn;
    memcpy(inst->block, s->block, inst->n_block * sizeof(double));
    inst->p_version++;
    return RT_OK;
}

static const char MAGIC[8] = "ticsfmu";

size_t rt_state_size(const rt_instance *inst)
{
    return sizeof MAGIC + sizeof(size_t) + sizeof(rt_dyn_header) + inst->n_block * sizeof(double);
}

int rt_state_serialize(const rt_state *s, char *out, size_t size)
{
    size_t need = sizeof MAGIC + sizeof(size_t) + sizeof(rt_dyn_header) +
                  s->n_block * sizeof(double);
    if (size < need)
        return RT_ERROR;
    memcpy(out, MAGIC, sizeof MAGIC);
    out += sizeof MAGIC;
    memcpy(out, &s->n_block, sizeof(size_t));
    out += sizeof(size_t);
    memcpy(out, &s->dyn, sizeof(rt_dyn_header));
    out += sizeof(rt_dyn_header);
    memcpy(out, s->block, s->n_block * sizeof(double));
    return RT_OK;
}

rt_state *rt_state_deserialize(rt_instance *inst, const char *in, size_t size)
{
    size_t n_block;
    if (!in || size != rt_state_size(inst) || memcmp(in, MAGIC, sizeof MAGIC) != 0) {
        rt_logf(inst, RT_ERROR, "serialized FMU state has the wrong size or format");
        return NULL;
    }
    memcpy(&n_block, in + sizeof MAGIC, sizeof(size_t));
    if (n_block != inst->n_block) {
        rt_logf(inst, RT_ERROR, "serialized FMU state belongs to a different model");
        return NULL;
    }
    rt_dyn_header dyn;
    in += sizeof MAGIC + sizeof(size_t);
    memcpy(&dyn, in, sizeof(rt_dyn_header));
    if (!header_ok(inst, &dyn)) {
        rt_logf(inst, RT_ERROR, "serialized FMU state is damaged (inconsistent header: mode "
                "%d, history %d at slot %d)", dyn.mode, dyn.hist_n, dyn.hist_head);
        return NULL;
    }
    rt_state *s = rt_state_new(inst);
    if (!s)
        return NULL;
    s->dyn = dyn;
    memcpy(s->block, in + sizeof(rt_dyn_header), n_block * sizeof(double));
    return s;
}
