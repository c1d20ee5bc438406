/* tics FMU runtime: the model-independent part of every tics FMU.
 *
 * A model is a table (rt_model) plus a few generated functions (model.c, written by
 * toolbox.fmi from a ModelSpec): the equations f and h (CasADi-generated), value-reference
 * getters and setters (one switch per type).  core.c holds the state machine, the
 * fixed-step integrator, the seeded random numbers, the input-delay history and the FMU
 * state; fmi2.c and fmi3.c map the FMI 2.0 / 3.0 co-simulation APIs onto core.c.
 *
 * No global mutable state: everything lives in one rt_instance per fmi2Instantiate /
 * fmi3InstantiateCoSimulation, so several instances coexist in one process.
 */
#ifndef TICS_RUNTIME_H
#define TICS_RUNTIME_H

#include <stddef.h>
#include <stdint.h>

/* Only the fmi2* / fmi3* functions are exported (their headers mark them visible), also
 * when another build system compiles sources/ without -fvisibility=hidden: two FMUs in one
 * process must never resolve each other's rt_* symbols. */
#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#define RT_VISIBILITY_PUSHED
#endif

#define RT_OK 0
#define RT_WARNING 1
#define RT_ERROR 3

/* interface states (FMI 2 and 3 share them for co-simulation) */
enum rt_mode {
    RT_INSTANTIATED = 1 << 0,
    RT_INIT = 1 << 1,
    RT_STEP = 1 << 2,
    RT_TERMINATED = 1 << 3,
    RT_FAILED = 1 << 4
};

/* samples of input history kept for the input delay (ring buffer) */
#define RT_HISTORY 4096

enum rt_type { RT_REAL = 0, RT_INTEGER = 1 };

/* what a value reference names (the generated table rt_model.vars, indexed by it) */
enum rt_kind { RT_NONE = 0, RT_TIME, RT_INPUT, RT_OUTPUT, RT_PARAMETER };

typedef struct {
    unsigned char kind;     /* rt_kind; RT_NONE: no variable has this value reference */
    unsigned char type;     /* rt_type */
    int index;              /* into u, y or p */
} rt_var;

typedef struct {
    const char *name;
    unsigned vr;
    int type;               /* rt_type */
    int has_min, has_max;
    double min, max;
    int n_choices;          /* > 0: the value must be one of choices */
    const double *choices;
} rt_param_info;

struct rt_instance;

typedef struct {
    const char *identifier;
    const char *token;      /* FMI 2 guid / FMI 3 instantiationToken */
    int continuous;         /* 1: f is dx/dt (RK4); 0: f is x_next per communication step */
    int nx, nu, ny, np, nw;
    const double *x_start, *u_start, *p_start;
    const rt_param_info *params;
    int p_substeps;         /* parameter index of the RK4 substep count, or -1 */
    int p_delay;            /* parameter index of the input delay [s], or -1 */
    int p_seed;             /* parameter index of the random seed, or -1 */
    int has_x0;             /* 1: x0 = x0(u, p) at exitInitializationMode */
    /* generated equations; return 0 on success */
    int (*f)(struct rt_instance *, const double *x, const double *u, double dt, double *out);
    int (*h)(struct rt_instance *, const double *x, const double *u, double dt, double *out);
    int (*x0)(struct rt_instance *, const double *u, double *out);
    /* value reference -> variable: a table, so that an access is an index, not a call */
    const rt_var *vars;
    unsigned n_vars;        /* entries in vars: the largest value reference + 1 */
    /* work sizes of the CasADi functions (maxima over f, h, x0) */
    size_t sz_arg, sz_res, sz_iw, sz_w;
    /* 0 when no noise sample can change the result (then none is drawn); NULL: always 1 */
    int (*noise_active)(const struct rt_instance *);
    /* continuous models, optional: one RK4 substep of size dt from x (the four stages in
     * one generated function, the same arithmetic as four calls of f); writes the stage
     * derivatives k1, k2, k3 (3 nx doubles, for the stability check) to k and the new
     * state to x_next. Returns 0 on success, 1 on failure, -1 when this substep must be
     * integrated with f instead (then nothing is written that the runtime keeps). */
    int (*substep)(struct rt_instance *, const double *x, const double *u, double dt,
                   double *k, double *x_next);
    /* optional: fills the generated code's memos in the work array once, at rt_new */
    void (*init_work)(struct rt_instance *);
} rt_model;

/* Everything that a FMU state must save is in rt_dyn: a fixed header and one block of
 * doubles, so save/restore is a pair of memcpy. */
typedef struct {
    int mode;
    int outputs_valid;
    double t_start;         /* start time of the experiment */
    double t_base;          /* time at which the current constant step began */
    double h;               /* current communication step size */
    uint64_t k;             /* steps of size h since t_base: t = t_base + k*h */
    double t;
    uint64_t rng[4];        /* xoshiro256** state */
    int hist_n, hist_head;  /* input history fill and next slot */
    int unstable_substeps;  /* consecutive RK4 substeps that looked unstable (rk4) */
    double last_rate;       /* max |dx/dt| at the start of the previous substep */
} rt_dyn_header;

typedef void (*rt_log_fn)(struct rt_instance *, int status, const char *category,
                          const char *message);

/* written at rt_new and cleared at rt_free: the API layer refuses a pointer that does not
 * carry it (a freed instance or a foreign pointer) instead of using it */
#define RT_INSTANCE_MAGIC 0x74696373u

/* consecutive RK4 substeps with an estimated dt*|lambda| beyond the stability limit and a
 * derivative that at least doubled, after which doStep reports divergence (2^12 growth) */
#define RT_UNSTABLE_SUBSTEPS 12
/* RK4's stability interval on the negative real axis is about [-2.785, 0] */
#define RT_RK4_LIMIT 2.785

typedef struct rt_instance {
    unsigned magic;
    struct rt_instance *next_live;  /* registry of live instances (core.c) */
    const rt_model *model;
    char *name;
    rt_log_fn log;          /* set by the API layer */
    void *api;              /* API layer data (callbacks, environment) */
    int logging_on;
    /* bumped whenever the parameters may change, so that the generated code can keep
     * parameter-only terms from one call to the next */
    unsigned long p_version;
    unsigned long noise_version;    /* p_version at which noise_on was decided (core.c) */
    int noise_on;
    rt_dyn_header dyn;
    size_t n_block;         /* doubles in block */
    double *block;          /* x, u, p, y, w, history times, history inputs */
    double *x, *u, *p, *y, *w, *hist_t, *hist_u;
    double *ueff;           /* input after delay (scratch) */
    double *rk;             /* RK4 scratch: 5 * nx */
    const double **arg;
    double **res;
    long long *iw;
    double *wk;
} rt_instance;

typedef struct {
    rt_dyn_header dyn;
    size_t n_block;
    double block[];
} rt_state;

/* core.c */
rt_instance *rt_new(const rt_model *model, const char *name, rt_log_fn log, void *api,
                    int logging_on);
void rt_free(rt_instance *inst);
int rt_release(rt_instance *inst);
void rt_logf(rt_instance *inst, int status, const char *fmt, ...);
int rt_refused(rt_instance *inst, const char *function);
void rt_reset(rt_instance *inst);
int rt_setup(rt_instance *inst, double t_start);
int rt_enter_init(rt_instance *inst);
int rt_exit_init(rt_instance *inst);
int rt_do_step(rt_instance *inst, double t, double h);
int rt_terminate(rt_instance *inst);
int rt_get_integer(rt_instance *inst, unsigned vr, int *value);
int rt_set_integer(rt_instance *inst, unsigned vr, int value);
/* the same for n value references at once (one call per FMI get or set) */
int rt_get_reals(rt_instance *inst, const unsigned *vr, size_t n, double *values);
int rt_set_reals(rt_instance *inst, const unsigned *vr, size_t n, const double *values);
int rt_get_integers(rt_instance *inst, const unsigned *vr, size_t n, int *values);
int rt_set_integers(rt_instance *inst, const unsigned *vr, size_t n, const int *values);
int rt_set_parameter(rt_instance *inst, int index, double value, const char *name);
int rt_set_input(rt_instance *inst, int index, double value);
int rt_get_output(rt_instance *inst, int index, double *value);
int rt_unknown_vr(rt_instance *inst, const char *what, unsigned vr);
rt_state *rt_state_new(rt_instance *inst);
void rt_state_save(rt_instance *inst, rt_state *s);
int rt_state_load(rt_instance *inst, const rt_state *s);
int rt_state_fits(rt_instance *inst, const rt_state *s, const char *function);
size_t rt_state_size(const rt_instance *inst);
int rt_state_serialize(const rt_state *s, char *out, size_t size);
rt_state *rt_state_deserialize(rt_instance *inst, const char *in, size_t size);

/* A live instance: not NULL and not freed (inline: every FMI call asks) */
static inline int rt_live(const rt_instance *inst)
{
    return inst && inst->magic == RT_INSTANCE_MAGIC;
}

/* The call is allowed in the instance's mode; else logged and refused */
static inline int rt_allowed(rt_instance *inst, const char *function, int modes)
{
    return (inst->dyn.mode & modes) ? 1 : rt_refused(inst, function);
}

/* model.c (generated) */
extern const rt_model rt_model_info;

#ifdef RT_VISIBILITY_PUSHED
#pragma GCC visibility pop
#undef RT_VISIBILITY_PUSHED
#endif

#endif
