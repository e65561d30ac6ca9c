/*
 * sandbox.safety._kernel: the safety layer's per-tick state and arithmetic in C.
 *
 * Type Kernel: a transcription of sandbox/safety/kernel.py's PyKernel, the reference, with
 * its interface (the module docstring there lists it): the same constructor, methods and
 * getters, the same result tuple. Each function here transcribes one function of the Python
 * code on plain doubles, with the same variable names and the same order of operations and
 * no fused multiply-add (../_floats.h), so that both give the same floats to the bit
 * (tests/test_kernel.py compares them on every tick): update_reference
 * (PyKernel._update_reference), barrier_rows (barrier.py), solve_without_osqp,
 * project_few and solve_active_set (qp.py), repulsion (apf.py), update_intention
 * (IntentionState.update in intention.py), settle (PyKernel._settle), finish_tick
 * (PyKernel._finish with intention.detect), and the physical barriers of physical.py:
 * box_sdf, phys_barrier (barrier, _gradient), make_row, scene_motion and offsets_at
 * (_motion, _offsets), phys_tick (tick), phys_objects (_objects), phys_expand (_expand),
 * phys_limits (_limits), reach_row (_reach_row), phys_grow (grow), phys_bound_reach
 * (bound_reach). What needs a general solver stays in Python (SafetyLayer): OSQP, the
 * braking fallback, and the external method's input.
 *
 * One tick, from Python:
 *
 *     raw = kernel.step(p_reference, p_follower)   # p_follower: 3 numbers or None
 *     while raw is None:                           # OSQP, the braking fallback, or the
 *         target, A, b = kernel.pending()          # caller's method (awaiting_method)
 *         raw = kernel.finish(ux, uy, uz, solve_path, qp_ok)   # None: pending() again
 *
 * raw is one tuple, its items named by the module's RESULT_FIELDS (enum Result below), the
 * 3-vectors and the per-boundary values as tuples of floats (bools for interaction and e2),
 * which StepResult reads lazily. configure takes the SafetyConfig fields named by
 * CONFIG_FIELDS (the Config struct below, whose members carry the same names).
 *
 * The state (the proxy, the reference filter, the geometry and intention state of every
 * boundary, the scene of the physical barriers) lives in the Kernel object; the methods
 * set_* / reset / configure / set_intention write it and the getters read it. A tick
 * allocates nothing but its result (the tuple and the numbers in it): the setters size the
 * scratch of the physical rows (spheres x objects + 8 rows). The spheres' offsets are
 * computed only when an object is near enough to be expanded, and kept while the yaw and
 * the opening stay (the Python computes them all every tick: the same floats).
 * A Kernel holds no Python object but interned strings, the last results' confidence and
 * Delta h tuples and the solve path of a pending tick, and the module has no mutable global
 * state beyond the type object.
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "../_floats.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846 /* math.pi */
#endif

#define APF_MIN_DISTANCE 1e-3  /* apf._MIN_DISTANCE [m] */
#define FEASIBILITY_TOL 1e-9   /* qp._FEASIBILITY_TOL [m/s^2] */
#define DEPENDENT_TOL 1e-12    /* qp._DEPENDENT_TOL */
#define STATIONARITY_TOL 1e-20 /* qp._STATIONARITY_TOL */
#define ACTIVE_SET_MAX_STEPS 50 /* qp.ACTIVE_SET_MAX_STEPS */
#define YAW_GUARD 0.01         /* physical.YAW_GUARD [m] */
#define U_GROWTH 1.25          /* physical.U_GROWTH */
#define ACTIVE_TOL 1e-6        /* kernel._ACTIVE_TOL */
#define N_LIMIT_ROWS 8         /* the table's, the workspace box's six faces, the reach's */

/* physical.SPHERE, BOX (an object's shape), PLANE, INSIDE: the kinds of a physical row */
enum { KIND_SPHERE, KIND_BOX, KIND_PLANE, KIND_INSIDE };

/* kernel.KERNEL_METHODS; external: the safe input is the caller's (a Python method) */
enum { METHOD_IA_ACBF, METHOD_CBF, METHOD_APF, METHOD_NONE, METHOD_EXTERNAL };
static const char *const METHOD_NAMES[] = {"ia-acbf", "cbf", "apf", "none", "external"};
#define N_METHODS 5
enum { FILTER_NONE, FILTER_LOWPASS_HYSTERESIS };
static const char *const INTENTION_FILTER_NAMES[] = {"none", "lowpass-hysteresis"};
#define N_INTENTION_FILTERS 2
enum { RECOVERY_SAFE, RECOVERY_PAPER };
static const char *const RECOVERY_NAMES[] = {"safe", "paper"};
#define N_RECOVERIES 2
enum { PATH_FREE, PATH_CLOSED_FORM, PATH_ACTIVE_SET, PATH_SOLVER };  /* PATH_SOLVER: Python takes over */

/* The items of the result tuple of a tick, in order; their names are RESULT_FIELDS. */
enum Result {
    R_U_NOMINAL, R_U_SAFE, R_POSITION, R_VELOCITY, R_H_TILDE, R_CONFIDENCE, R_DELTA_H,
    R_INTERACTION, R_E1, R_E2, R_E3, R_E4, R_RHO, R_QP_OK, R_SOLVE_PATH, R_PHYSICAL_MARGIN,
    R_PHYSICAL_ACTIVE, R_YAW_BLOCKED, N_RESULT
};
static const char *const RESULT_NAMES[N_RESULT] = {
    [R_U_NOMINAL] = "u_nominal", [R_U_SAFE] = "u_safe", [R_POSITION] = "position",
    [R_VELOCITY] = "velocity", [R_H_TILDE] = "h_tilde", [R_CONFIDENCE] = "confidence",
    [R_DELTA_H] = "delta_h", [R_INTERACTION] = "interaction", [R_E1] = "e1", [R_E2] = "e2",
    [R_E3] = "e3", [R_E4] = "e4", [R_RHO] = "rho", [R_QP_OK] = "qp_ok",
    [R_SOLVE_PATH] = "solve_path", [R_PHYSICAL_MARGIN] = "physical_margin",
    [R_PHYSICAL_ACTIVE] = "physical_active", [R_YAW_BLOCKED] = "yaw_blocked",
};

/* The SafetyConfig values the tick uses, each member named as its SafetyConfig field. */
typedef struct {
    int method;                /* METHOD_* */
    double proxy_mass;         /* [kg] */
    int physical_barriers;     /* the physical rows act after every method */
    double clearance;          /* [m] of the physical barriers */
    int has_barrier_mass;      /* barrier_mass is not None */
    double barrier_mass;       /* [kg] */
    double stiffness, damping; /* K_p [N/m], D_p [N s/m] */
    double reference_filter_hz;
    int reference_acceleration;
    double alpha1, alpha2;     /* [1/s] */
    int has_u_max;             /* u_max is not None */
    double u_max;              /* [N] */
    double p_ref, h_ref, u_ref1, u_ref2;
    int intention_filter;       /* FILTER_* */
    int recovery;               /* RECOVERY_* */
    double intention_filter_hz; /* [Hz] */
    double h_ref_hysteresis;    /* [m] */
    double apf_gain, apf_influence;
    int fast_path;
} Config;

/* How configure reads a Config member from its keyword argument. */
enum FieldKind { FIELD_CHOICE, FIELD_DOUBLE, FIELD_OPTIONAL_DOUBLE, FIELD_FLAG };
typedef struct {
    const char *name;
    enum FieldKind kind;
    size_t offset;     /* of the member in Config */
    size_t has_offset; /* FIELD_OPTIONAL_DOUBLE: of its int "is not None" */
    const char *const *choices; /* FIELD_CHOICE: the allowed names, the member their index */
    int n_choices;
} ConfigField;

#define DOUBLE_FIELD(f) {#f, FIELD_DOUBLE, offsetof(Config, f), 0, NULL, 0}
#define OPTIONAL_FIELD(f)                                                                  \
    {#f, FIELD_OPTIONAL_DOUBLE, offsetof(Config, f), offsetof(Config, has_##f), NULL, 0}
#define FLAG_FIELD(f) {#f, FIELD_FLAG, offsetof(Config, f), 0, NULL, 0}
#define CHOICE_FIELD(f, names, n) {#f, FIELD_CHOICE, offsetof(Config, f), 0, names, n}

/* The keyword arguments of configure, in SafetyConfig's order; their names are CONFIG_FIELDS. */
static const ConfigField CONFIG[] = {
    CHOICE_FIELD(method, METHOD_NAMES, N_METHODS),
    DOUBLE_FIELD(proxy_mass),
    FLAG_FIELD(physical_barriers),
    DOUBLE_FIELD(clearance),
    OPTIONAL_FIELD(barrier_mass),
    DOUBLE_FIELD(stiffness),
    DOUBLE_FIELD(damping),
    DOUBLE_FIELD(reference_filter_hz),
    FLAG_FIELD(reference_acceleration),
    DOUBLE_FIELD(alpha1),
    DOUBLE_FIELD(alpha2),
    OPTIONAL_FIELD(u_max),
    DOUBLE_FIELD(p_ref),
    DOUBLE_FIELD(h_ref),
    DOUBLE_FIELD(u_ref1),
    DOUBLE_FIELD(u_ref2),
    CHOICE_FIELD(intention_filter, INTENTION_FILTER_NAMES, N_INTENTION_FILTERS),
    DOUBLE_FIELD(intention_filter_hz),
    DOUBLE_FIELD(h_ref_hysteresis),
    CHOICE_FIELD(recovery, RECOVERY_NAMES, N_RECOVERIES),
    DOUBLE_FIELD(apf_gain),
    DOUBLE_FIELD(apf_influence),
    FLAG_FIELD(fast_path),
};
#define N_CONFIG ((Py_ssize_t)(sizeof CONFIG / sizeof CONFIG[0]))

/* One spherical boundary: its geometry, its parameters and state, and this tick's values. */
typedef struct {
    double c[3], c_dot[3], c_ddot[3]; /* centre [m], its velocity and acceleration */
    double r0;                        /* initial radius [m] */
    double margin;                    /* radius growth on top of r0 [m] */
    int enabled;                      /* its row constrains the proxy */
    /* eqs. (18)-(21): r, D, k, c1, c2 and the saturations of Delta h */
    double growth_rate, decay_rate, learning_gain, c1, c2, delta_h_min, delta_h_max;
    /* IntentionState: phase, confidence at the phase switch, time in phase, c_t, Delta h */
    int growing;
    double c0, t, confidence, delta_h;
    /* this tick */
    double delta_h_start; /* Delta h at the start of the tick [m] */
    double radius;     /* r0 + margin - Delta h at the start of the tick [m] */
    double a[3], b;    /* barrier row a . u >= b */
    double h_tilde;    /* h~ at the current state [m] */
    double normal[3];  /* n_c, centre to proxy after a coasting step */
    double h_new;      /* h~ at the new position, with the new Delta h [m] */
    double h_lowpass;  /* the intention filter's h~ low-passed [m] */
    int e2, interaction; /* e2 is also last tick's, for the hysteresis */
} BoundaryState;

/* A row in force (enabled), gathered for the QP. */
typedef struct {
    double a[3], b, slack;
} Row;

/* physical.Consts: what every physical row of a tick shares. */
typedef struct {
    double dt, alpha1;
    double lam;   /* 1 - alpha2 dt */
    double k_psi; /* 1 / ((1 + alpha1 dt) dt) */
    double inv_dt, inv_dt2, inv_m;
    double mass;  /* the barrier's (model) mass [kg] */
    double drop;  /* 1 / (1 + alpha1 dt) */
} Consts;

/* physical.Row: one physical barrier's row a . u >= b and what finishing the tick needs. */
typedef struct {
    double a[3], b, h, u_drop;
    int kind;       /* KIND_* */
    double size[3]; /* a sphere's radius, a box's half extents, a plane's normal, the reach's R */
    double radius;  /* what the barrier subtracts from the shape's function [m] */
    double e_c[3];  /* the position relative to the row's centre after a coasting step */
} PhysRow;

/* An object left out whole (physical.Tick.skipped): its index and u_drop. */
typedef struct {
    Py_ssize_t j;
    double u_drop;
} Skipped;

/* The slots of the spheres' offsets (physical._Motion): at the last tick, now, at the next,
 * and at the next yaw with this tick's opening. */
enum { OFF_BEFORE, OFF_NOW, OFF_AFTER, OFF_TURNED, N_OFFSETS };

/* physical.Scene: the geometry the physical barriers see. */
typedef struct {
    Py_ssize_t n_spheres;
    double (*spheres)[7]; /* b_k (3), rho_k, d_k (3) in the yaw-0 frame */
    int *moving;          /* d_k != 0: the sphere moves with the opening */
    double gap[3];        /* CollisionModel.gap */
    double bound_fixed, bound_moving; /* max ||b_k|| + rho_k [m] */
    Py_ssize_t m;         /* objects */
    int *kinds;           /* KIND_SPHERE, KIND_BOX */
    double (*sizes)[3], (*centers)[3], (*velocities)[3], (*accelerations)[3];
    int *enabled;
    int *between;         /* each object between the finger pads (no barrier to the fingers) */
    double table, low[3], high[3], reach_center[3], reach_radius;
    double yaws[3];       /* at the last tick, now, at the next [rad] */
    double opening, opening_rate;
    /* _offsets of every sphere in a slot, kept while the slot's yaw and opening are the same
     * to the bit (set_collision forgets them) */
    double (*offsets[N_OFFSETS])[3];
    int offsets_valid[N_OFFSETS];
    double offsets_yaw[N_OFFSETS], offsets_q[N_OFFSETS];
    /* the spheres' lowest point (s_z - rho, min over k) at three openings, kept alike;
     * b_z - rho of the spheres whose b_z + q d_z - rho is that for every finite q, their
     * lowest, and the others' indices */
    int lowest_valid;
    double lowest_q[3], lowest_z[3];
    double lowest_fixed;
    Py_ssize_t *rising, n_rising;
} Scene;

/* physical._Motion: the offsets (NULL until an object needs them, motion_offsets), the
 * openings at the last and next tick, the bounding radius and the sweep. */
typedef struct {
    const double (*before)[3], (*now)[3], (*after)[3], (*turned)[3];
    double q_before, q_after;
    double bound, sweep;
    int turned_on; /* _Motion.turned is not empty: the yaw turns (and there are spheres) */
} Motion;

typedef struct {
    PyObject_HEAD
    Py_ssize_t n;       /* boundaries, fixed at construction */
    BoundaryState *bd;  /* n */
    Row *rows;          /* n + capacity: the QP's rows (while pending: pending()'s A) */
    double dt;          /* tick [s], fixed at construction */
    int configured;
    Config cfg;
    /* derived from cfg by configure */
    double model_mass;  /* the mass the barrier rows assume: barrier_mass, else proxy_mass */
    double mff;         /* the M_p a_r feed-forward of eq. (10): proxy_mass or 0 */
    double filter_gain; /* of the reference filter, 1 - exp(-2 pi f dt) */
    double event_gain;  /* of the intention filter, intention.lowpass_gain */
    double h_release;   /* h_ref + h_ref_hysteresis [m] */
    /* the intention filter: u_no and u_p low-passed [N]; h_lowpass of each boundary is
     * started at h~ on the first tick after a reset */
    double u_no_lowpass[3], u_p_lowpass[3];
    int h_lowpass_started;
    /* the proxy */
    double p[3], v[3];
    /* the reference filter: last sample, filtered velocity and acceleration */
    int has_p_ref_prev;
    double p_ref_prev[3], v_ref[3], a_ref[3];
    /* the physical barriers: the scene, the row constants, and the rows of the tick in
     * progress (physical.Tick) in scratch of `capacity` rows, sized by the setters */
    Scene sc;
    Consts pc;
    Py_ssize_t capacity;    /* n_spheres * m + N_LIMIT_ROWS */
    PhysRow *prow;          /* capacity */
    Py_ssize_t n_prow;
    Skipped *skipped;       /* m */
    Py_ssize_t n_skipped;
    int yaw_blocked;
    Py_ssize_t reach_row;   /* the INSIDE row's index, -1: none */
    double reach_bound;     /* the input bound the reach row holds for [N] */
    Py_ssize_t *in_force;   /* capacity: the physical rows in force, indices into prow */
    Py_ssize_t n_in_force;
    /* the tick in progress; pending: step() returned None and waits for finish() (_Solve:
     * target on rows[0..n_rows), of which rows[0..n_base) the base; pending_method: the
     * caller's method's input still to come) */
    int pending, pending_method, pending_box, pending_physical;
    double target[3], u_bound;
    Py_ssize_t n_base, n_rows;
    PyObject *free_path;    /* the path when the target needs no change */
    double u_nominal[3];
    int has_follower;
    double p_follower[3];
    PyObject *path_free, *path_closed_form, *path_active_set, *path_method; /* interned */
    PyObject *last_confidence, *last_delta_h; /* the last results' tuples, reused if equal */
} KernelObject;

/* -- reading arguments ------------------------------------------------------------------- */

/* A 3-vector: a 1-D float64 buffer (a numpy array, without the numpy C API) or any sequence
 * of 3 numbers (tuple, list, an array of another dtype). */
static int
read_vec3(PyObject *obj, double out[3], const char *what)
{
    if (!PyTuple_Check(obj) && !PyList_Check(obj) && PyObject_CheckBuffer(obj)) {
        Py_buffer view;
        if (PyObject_GetBuffer(obj, &view, PyBUF_RECORDS_RO) == 0) {
            int ok = view.ndim == 1 && view.shape[0] == 3 && view.itemsize == 8 &&
                     view.format != NULL && strcmp(view.format, "d") == 0;
            if (ok) {
                for (int j = 0; j < 3; j++)
                    memcpy(&out[j], (const char *)view.buf + j * view.strides[0], sizeof(double));
            }
            PyBuffer_Release(&view);
            if (ok)
                return 0;
        }
        else {
            PyErr_Clear(); /* not exportable as records: read it as a sequence */
        }
    }
    return read_doubles(obj, 3, out, what);
}

/* A sequence of n 3-vectors into out[0..n). */
static int
read_rows3(PyObject *obj, Py_ssize_t n, double (*out)[3], const char *what)
{
    PyObject *seq = PySequence_Fast(obj, "");
    if (seq == NULL) {
        PyErr_Format(PyExc_TypeError, "%s must be a sequence of %zd 3-vectors", what, n);
        return -1;
    }
    if (PySequence_Fast_GET_SIZE(seq) != n) {
        PyErr_Format(PyExc_ValueError, "%s must have %zd rows, got %zd", what, n,
                     PySequence_Fast_GET_SIZE(seq));
        Py_DECREF(seq);
        return -1;
    }
    PyObject **items = PySequence_Fast_ITEMS(seq);
    for (Py_ssize_t i = 0; i < n; i++) {
        if (read_vec3(items[i], out[i], what) < 0) {
            Py_DECREF(seq);
            return -1;
        }
    }
    Py_DECREF(seq);
    return 0;
}

/* -- building results -------------------------------------------------------------------- */

/* The double at `offset` in every BoundaryState, as a tuple of floats. */
static PyObject *
boundary_doubles(const KernelObject *k, size_t offset)
{
    PyObject *out = PyTuple_New(k->n);
    if (out == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < k->n; i++) {
        PyObject *item = PyFloat_FromDouble(*(const double *)((const char *)&k->bd[i] + offset));
        if (item == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyTuple_SET_ITEM(out, i, item);
    }
    return out;
}

/* The int flag at `offset` in every BoundaryState, as a tuple of bools. */
static PyObject *
boundary_flags(const KernelObject *k, size_t offset)
{
    PyObject *out = PyTuple_New(k->n);
    if (out == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < k->n; i++)
        PyTuple_SET_ITEM(out, i, PyBool_FromLong(*(const int *)((const char *)&k->bd[i] + offset)));
    return out;
}

/* boundary_doubles, or the tuple in *cache when it holds the same values to the bit (a
 * tuple is immutable: the confidences and Delta h of boundaries left alone repeat tick after
 * tick, and 64 boundaries' floats cost ~2 us to build); *cache then holds the new one. */
static PyObject *
cached_doubles(const KernelObject *k, size_t offset, PyObject **cache)
{
    PyObject *last = *cache;
    if (last != NULL) {
        Py_ssize_t i = 0;
        for (; i < k->n; i++) {
            const double v = *(const double *)((const char *)&k->bd[i] + offset);
            const double w = PyFloat_AS_DOUBLE(PyTuple_GET_ITEM(last, i));
            if (memcmp(&v, &w, sizeof v) != 0)
                break;
        }
        if (i == k->n)
            return Py_NewRef(last);
    }
    PyObject *out = boundary_doubles(k, offset);
    if (out != NULL)
        Py_XSETREF(*cache, Py_NewRef(out));
    return out;
}

#define BOUNDARY_DOUBLES(k, field) boundary_doubles((k), offsetof(BoundaryState, field))
#define CACHED_DOUBLES(k, field, cache) \
    cached_doubles((k), offsetof(BoundaryState, field), (cache))
#define BOUNDARY_FLAGS(k, field) boundary_flags((k), offsetof(BoundaryState, field))

/* -- the tick ---------------------------------------------------------------------------- */

/* PyKernel._update_reference: filtered finite-difference reference velocity v_r and
 * acceleration a_r (kernel.py). The first sample has no difference: both stay. */
static void
update_reference(KernelObject *k, const double r[3], double v_r[3], double a_r[3])
{
    if (k->has_p_ref_prev) {
        const double g = k->filter_gain, inv_dt = 1.0 / k->dt;
        for (int j = 0; j < 3; j++) {
            double v = k->v_ref[j], a = k->a_ref[j];
            double nv = v + g * ((r[j] - k->p_ref_prev[j]) * inv_dt - v);
            k->a_ref[j] = a + g * ((nv - v) * inv_dt - a);
            k->v_ref[j] = nv;
        }
    }
    k->has_p_ref_prev = 1;
    memcpy(k->p_ref_prev, r, sizeof k->p_ref_prev);
    memcpy(v_r, k->v_ref, sizeof k->v_ref);
    memcpy(a_r, k->a_ref, sizeof k->a_ref);
}

/* barrier.barrier_rows: the discrete exponential-CBF row of every boundary (eqs. 2-5, 12-13,
 * 24; barrier.py's docstring derives it). psi_k = (h~_k - h~_{k-1}) / dt + alpha1 h~_k and the
 * row n_c . u / m >= (lambda psi_k + h~_k / dt) / ((1 + alpha1 dt) dt) - (||e_c|| - r~) / dt^2,
 * with e_c the relative position after a coasting step. */
static void
barrier_rows(KernelObject *k)
{
    const double dt = k->dt, alpha1 = k->cfg.alpha1;
    const double lam = 1.0 - k->cfg.alpha2 * dt;
    const double k_psi = 1.0 / ((1.0 + alpha1 * dt) * dt);
    const double inv_dt = 1.0 / dt, inv_dt2 = 1.0 / (dt * dt), inv_m = 1.0 / k->model_mass;
    for (Py_ssize_t i = 0; i < k->n; i++) {
        BoundaryState *bd = &k->bd[i];
        bd->delta_h_start = bd->delta_h;
        const double radius = bd->radius = bd->r0 + bd->margin - bd->delta_h;
        double e[3], w[3], back[3], f[3], n[3];
        for (int j = 0; j < 3; j++) {
            e[j] = k->p[j] - bd->c[j];                 /* e_k */
            w[j] = k->v[j] - bd->c_dot[j];             /* w_k */
            back[j] = e[j] - dt * w[j];                /* e_{k-1} */
            f[j] = e[j] + dt * (w[j] - dt * bd->c_ddot[j]); /* e_c */
        }
        const double h = sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) - radius;
        const double h_prev =
            sqrt(back[0] * back[0] + back[1] * back[1] + back[2] * back[2]) - radius;
        const double psi = (h - h_prev) * inv_dt + alpha1 * h;
        const double d_c = sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
        if (d_c > 1e-12) {
            for (int j = 0; j < 3; j++)
                n[j] = f[j] / d_c;
        }
        else { /* at the very centre any direction is a (sub)gradient of the distance */
            n[0] = 0.0;
            n[1] = 0.0;
            n[2] = 1.0;
        }
        bd->b = k_psi * (lam * psi + h * inv_dt) - (d_c - radius) * inv_dt2;
        for (int j = 0; j < 3; j++) {
            bd->a[j] = n[j] * inv_m;
            bd->normal[j] = n[j];
        }
        bd->h_tilde = h;
    }
}

static double
dot3(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* qp._feasible: every row satisfied up to tol. */
static int
feasible(const double u[3], const Row *rows, Py_ssize_t m, double tol)
{
    for (Py_ssize_t i = 0; i < m; i++) {
        const double *a = rows[i].a;
        if (a[0] * u[0] + a[1] * u[1] + a[2] * u[2] - rows[i].b < -tol)
            return 0;
    }
    return 1;
}

/* The box |u_j| <= u_max of SafetyQP, as `max(map(abs, u)) <= u_max` (NaN: outside);
 * use_box 0: no box (u_max None). */
static int
in_box(const KernelObject *k, int use_box, const double u[3])
{
    if (!use_box)
        return 1;
    double biggest = fabs(u[0]);
    for (int j = 1; j < 3; j++) {
        if (fabs(u[j]) > biggest)
            biggest = fabs(u[j]);
    }
    return biggest <= k->cfg.u_max;
}

/* qp.project_few: the exact projection of u_nominal on {u : A u >= b} when at most two rows
 * are active, accepted by the KKT conditions; 0 when it needs a general solver. */
static int
project_few(const double u_nominal[3], Row *rows, Py_ssize_t m, double u[3])
{
    const double ux = u_nominal[0], uy = u_nominal[1], uz = u_nominal[2];
    for (Py_ssize_t i = 0; i < m; i++) { /* < 0: violated */
        const double *a = rows[i].a;
        rows[i].slack = a[0] * ux + a[1] * uy + a[2] * uz - rows[i].b;
    }
    /* One active row i: u = u_no + lambda a_i with lambda = -slack_i / |a_i|^2 > 0. */
    for (Py_ssize_t i = 0; i < m; i++) {
        if (!(rows[i].slack < 0.0))
            continue;
        const double *a = rows[i].a;
        const double lam = -rows[i].slack / dot3(a, a);
        u[0] = ux + lam * a[0];
        u[1] = uy + lam * a[1];
        u[2] = uz + lam * a[2];
        if (feasible(u, rows, m, FEASIBILITY_TOL))
            return 1;
    }
    /* Two active rows {i, j}, i violated: the 2x2 Gram system for the multipliers. */
    for (Py_ssize_t i = 0; i < m; i++) {
        if (!(rows[i].slack < 0.0))
            continue;
        const double *ai = rows[i].a;
        const double g_ii = dot3(ai, ai), r_i = -rows[i].slack;
        for (Py_ssize_t j = 0; j < m; j++) {
            if (j == i)
                continue;
            const double *aj = rows[j].a;
            const double g_ij = dot3(ai, aj), g_jj = dot3(aj, aj), r_j = -rows[j].slack;
            const double det = g_ii * g_jj - g_ij * g_ij;
            if (det <= 1e-12 * g_ii * g_jj) /* parallel rows */
                continue;
            const double lam_i = (g_jj * r_i - g_ij * r_j) / det;
            const double lam_j = (g_ii * r_j - g_ij * r_i) / det;
            if (lam_i < 0.0 || lam_j < 0.0)
                continue;
            u[0] = ux + lam_i * ai[0] + lam_j * aj[0];
            u[1] = uy + lam_i * ai[1] + lam_j * aj[1];
            u[2] = uz + lam_i * ai[2] + lam_j * aj[2];
            if (feasible(u, rows, m, FEASIBILITY_TOL))
                return 1;
        }
    }
    return 0;
}

/* qp._triple: a . (b x c). */
static double
triple3(const double a[3], const double b[3], const double c[3])
{
    return a[0] * (b[1] * c[2] - b[2] * c[1]) + a[1] * (b[2] * c[0] - b[0] * c[2]) +
           a[2] * (b[0] * c[1] - b[1] * c[0]);
}

/* qp._directions: a = N r + z over the q active rows; 0 when they are dependent. */
static int
directions(const Row *rows, const Py_ssize_t *active, int q, const double a[3], double r[3],
           double z[3])
{
    if (q == 0) {
        memcpy(z, a, 3 * sizeof(double));
        return 1;
    }
    if (q == 1) {
        const double *n = rows[active[0]].a;
        const double r1 = dot3(n, a) / dot3(n, n);
        r[0] = r1;
        for (int j = 0; j < 3; j++)
            z[j] = a[j] - r1 * n[j];
        return 1;
    }
    if (q == 2) {
        const double *n1 = rows[active[0]].a, *n2 = rows[active[1]].a;
        const double g11 = dot3(n1, n1), g12 = dot3(n1, n2), g22 = dot3(n2, n2);
        const double c1 = dot3(n1, a), c2 = dot3(n2, a);
        const double det = g11 * g22 - g12 * g12;
        if (det <= 1e-12 * g11 * g22)
            return 0;
        const double r1 = (g22 * c1 - g12 * c2) / det;
        const double r2 = (g11 * c2 - g12 * c1) / det;
        r[0] = r1;
        r[1] = r2;
        for (int j = 0; j < 3; j++)
            z[j] = a[j] - r1 * n1[j] - r2 * n2[j];
        return 1;
    }
    const double *n1 = rows[active[0]].a, *n2 = rows[active[1]].a, *n3 = rows[active[2]].a;
    const double det = triple3(n1, n2, n3);
    if (det * det <= 1e-24 * dot3(n1, n1) * dot3(n2, n2) * dot3(n3, n3))
        return 0;
    r[0] = triple3(a, n2, n3) / det;
    r[1] = triple3(n1, a, n3) / det;
    r[2] = triple3(n1, n2, a) / det;
    z[0] = z[1] = z[2] = 0.0;
    return 1;
}

enum { AS_SOLVED, AS_INFEASIBLE, AS_DEGENERATE };

/* qp.solve_active_set: Goldfarb and Idnani's dual method on the m rows; AS_SOLVED with u set,
 * or AS_INFEASIBLE / AS_DEGENERATE. */
static int
solve_active_set(const double u_nominal[3], const Row *rows, Py_ssize_t m, double u[3])
{
    double x0 = u_nominal[0], x1 = u_nominal[1], x2 = u_nominal[2];
    Py_ssize_t active[3];
    double lam[3];
    int q = 0, steps = 0;
    for (;;) {
        Py_ssize_t p = -1;
        double worst = -FEASIBILITY_TOL;
        for (Py_ssize_t i = 0; i < m; i++) {
            int is_active = 0;
            for (int j = 0; j < q; j++)
                is_active |= active[j] == i;
            if (is_active)
                continue;
            const double *a = rows[i].a;
            const double s = a[0] * x0 + a[1] * x1 + a[2] * x2 - rows[i].b;
            if (s < worst) {
                p = i;
                worst = s;
            }
        }
        if (p < 0) { /* the active rows hold with equality, unless rounding spoilt them */
            for (int j = 0; j < q; j++) {
                const double *a = rows[active[j]].a;
                if (fabs(a[0] * x0 + a[1] * x1 + a[2] * x2 - rows[active[j]].b) > FEASIBILITY_TOL)
                    return AS_DEGENERATE;
            }
            /* and x - u_nominal = sum lambda_j a_j (stationarity), up to rounding */
            double d0 = x0 - u_nominal[0], d1 = x1 - u_nominal[1], d2 = x2 - u_nominal[2];
            double size = d0 * d0 + d1 * d1 + d2 * d2;
            for (int j = 0; j < q; j++) {
                const double *a = rows[active[j]].a;
                d0 = d0 - lam[j] * a[0];
                d1 = d1 - lam[j] * a[1];
                d2 = d2 - lam[j] * a[2];
                size += lam[j] * lam[j] * dot3(a, a);
            }
            if (d0 * d0 + d1 * d1 + d2 * d2 > STATIONARITY_TOL * size)
                return AS_DEGENERATE;
            u[0] = x0;
            u[1] = x1;
            u[2] = x2;
            return AS_SOLVED;
        }
        const double *ap = rows[p].a;
        double lam_p = 0.0;
        for (;;) { /* until row p is added */
            double r[3], z[3], t;
            if (++steps > ACTIVE_SET_MAX_STEPS)
                return AS_DEGENERATE;
            if (!directions(rows, active, q, ap, r, z))
                return AS_DEGENERATE;
            double t_dual = INFINITY;
            int k = -1;
            for (int j = 0; j < q; j++) {
                if (r[j] > 0.0) {
                    const double tj = lam[j] / r[j];
                    if (tj < t_dual) {
                        t_dual = tj;
                        k = j;
                    }
                }
            }
            const double zz = z[0] * ap[0] + z[1] * ap[1] + z[2] * ap[2];
            double size = dot3(ap, ap); /* |a_p|^2 + sum |r_j n_j|^2 */
            for (int j = 0; j < q; j++) {
                const double *n = rows[active[j]].a;
                size += r[j] * r[j] * dot3(n, n);
            }
            if (zz <= DEPENDENT_TOL * size) { /* a_p in the active rows' span, up to rounding */
                if (k < 0)
                    return AS_INFEASIBLE;
                t = t_dual;
            } else {
                const double t_full = -(ap[0] * x0 + ap[1] * x1 + ap[2] * x2 - rows[p].b) / zz;
                if (t_full <= t_dual) { /* full step: row p holds, and joins */
                    x0 = x0 + t_full * z[0];
                    x1 = x1 + t_full * z[1];
                    x2 = x2 + t_full * z[2];
                    for (int j = 0; j < q; j++)
                        lam[j] = lam[j] - t_full * r[j];
                    active[q] = p;
                    lam[q] = lam_p + t_full;
                    q++;
                    break;
                }
                t = t_dual;
                x0 = x0 + t * z[0];
                x1 = x1 + t * z[1];
                x2 = x2 + t * z[2];
            }
            /* partial step: active row k's multiplier reaches 0, and it leaves */
            for (int j = 0; j < q; j++)
                lam[j] = lam[j] - t * r[j];
            lam_p += t;
            for (int j = k; j + 1 < q; j++) {
                active[j] = active[j + 1];
                lam[j] = lam[j + 1];
            }
            q--;
        }
    }
}

/* qp.solve_without_osqp, eq. (5), of u_no on the m rows in force: PATH_FREE (u_no is
 * safe), PATH_CLOSED_FORM or PATH_ACTIVE_SET with u set, or PATH_SOLVER when OSQP must
 * decide; use_box: the box |u_j| <= u_max applies. */
static int
solve_without_osqp(const KernelObject *k, const double u_no[3], Row *rows, Py_ssize_t m,
                   int use_box, double u[3])
{
    if (in_box(k, use_box, u_no) && feasible(u_no, rows, m, 0.0)) {
        memcpy(u, u_no, 3 * sizeof(double));
        return PATH_FREE;
    }
    if (k->cfg.fast_path && m > 0) {
        if (project_few(u_no, rows, m, u))
            return in_box(k, use_box, u) ? PATH_CLOSED_FORM : PATH_SOLVER;
        if (solve_active_set(u_no, rows, m, u) == AS_SOLVED && in_box(k, use_box, u))
            return PATH_ACTIVE_SET;
    }
    return PATH_SOLVER;
}

/* The rows of the boundaries into k->rows[0..): the enabled ones (enabled_only), or all;
 * returns how many. */
static Py_ssize_t
gather_boundary_rows(KernelObject *k, int enabled_only)
{
    Py_ssize_t m = 0;
    for (Py_ssize_t i = 0; i < k->n; i++) {
        const BoundaryState *bd = &k->bd[i];
        if (enabled_only && !bd->enabled)
            continue;
        memcpy(k->rows[m].a, bd->a, sizeof bd->a);
        k->rows[m].b = bd->b;
        m++;
    }
    return m;
}

/* apf.repulsion over the enabled boundaries: Khatib's F_i = eta (1/rho_i - 1/rho0) / rho_i^2 n_i
 * within the influence distance rho0, rho_i = h~_i clamped to 1 mm. */
static void
repulsion(const KernelObject *k, double force[3])
{
    force[0] = force[1] = force[2] = 0.0;
    for (Py_ssize_t i = 0; i < k->n; i++) {
        const BoundaryState *bd = &k->bd[i];
        if (!bd->enabled || !(bd->h_tilde <= k->cfg.apf_influence))
            continue;
        const double rho = APF_MIN_DISTANCE > bd->h_tilde ? APF_MIN_DISTANCE : bd->h_tilde;
        const double magnitude =
            k->cfg.apf_gain * (1.0 / rho - 1.0 / k->cfg.apf_influence) / (rho * rho);
        for (int j = 0; j < 3; j++)
            force[j] = force[j] + magnitude * bd->normal[j];
    }
}

/* -- the physical barriers (physical.py) -------------------------------------------------- */

/* physical.box_sdf: the signed distance of (x, y, z) to the box |x| <= hx, |y| <= hy,
 * |z| <= hz, and its gradient n (inside: the nearest face's normal; the first axis of equals). */
static double
box_sdf(double x, double y, double z, double hx, double hy, double hz, double n[3])
{
    const double qx = fabs(x) - hx, qy = fabs(y) - hy, qz = fabs(z) - hz;
    const double sx = x >= 0.0 ? 1.0 : -1.0;
    const double sy = y >= 0.0 ? 1.0 : -1.0;
    const double sz = z >= 0.0 ? 1.0 : -1.0;
    if (qx > 0.0 || qy > 0.0 || qz > 0.0) { /* outside: the distance to the nearest point */
        const double ox = qx > 0.0 ? qx : 0.0;
        const double oy = qy > 0.0 ? qy : 0.0;
        const double oz = qz > 0.0 ? qz : 0.0;
        const double d = sqrt(ox * ox + oy * oy + oz * oz);
        n[0] = sx * ox / d;
        n[1] = sy * oy / d;
        n[2] = sz * oz / d;
        return d;
    }
    if (qx >= qy && qx >= qz) {
        n[0] = sx;
        n[1] = 0.0;
        n[2] = 0.0;
        return qx;
    }
    if (qy >= qz) {
        n[0] = 0.0;
        n[1] = sy;
        n[2] = 0.0;
        return qy;
    }
    n[0] = 0.0;
    n[1] = 0.0;
    n[2] = sz;
    return qz;
}

/* physical.distance: the object's signed distance at (x, y, z) relative to its centre. */
static double
phys_distance(int kind, const double size[3], double x, double y, double z)
{
    if (kind == KIND_SPHERE)
        return sqrt(x * x + y * y + z * z) - size[0];
    double n[3];
    return box_sdf(x, y, z, size[0], size[1], size[2], n);
}

/* physical.barrier: a row's barrier function g at (x, y, z), relative to its centre [m]. */
static double
phys_barrier(int kind, const double size[3], double radius, double x, double y, double z)
{
    if (kind == KIND_PLANE)
        return size[0] * x + size[1] * y + size[2] * z - radius;
    if (kind == KIND_INSIDE)
        return size[0] - sqrt(x * x + y * y + z * z);
    return phys_distance(kind, size, x, y, z) - radius;
}

/* physical.barrier and physical._gradient at one point f, sharing their square root or box
 * distance (the same floats as computing each on its own). */
static double
barrier_and_gradient(int kind, const double size[3], double radius, const double f[3],
                     double n[3])
{
    const double x = f[0], y = f[1], z = f[2];
    if (kind == KIND_PLANE) {
        n[0] = size[0];
        n[1] = size[1];
        n[2] = size[2];
        return size[0] * x + size[1] * y + size[2] * z - radius;
    }
    if (kind == KIND_BOX)
        return box_sdf(x, y, z, size[0], size[1], size[2], n) - radius;
    const double d = sqrt(x * x + y * y + z * z);
    if (d > 1e-12) {
        if (kind == KIND_INSIDE) {
            n[0] = -x / d;
            n[1] = -y / d;
            n[2] = -z / d;
        }
        else {
            n[0] = x / d;
            n[1] = y / d;
            n[2] = z / d;
        }
    }
    else { /* at a sphere's very centre: up */
        n[0] = 0.0;
        n[1] = 0.0;
        n[2] = 1.0;
    }
    if (kind == KIND_INSIDE)
        return size[0] - d;
    return d - size[0] - radius;
}

/* physical.consts: the row constants for the tick dt [s], rates alpha1, alpha2 [1/s] and
 * mass [kg]. */
static Consts
phys_consts(double dt, double alpha1, double alpha2, double mass)
{
    Consts k;
    k.dt = dt;
    k.alpha1 = alpha1;
    k.lam = 1.0 - alpha2 * dt;
    k.k_psi = 1.0 / ((1.0 + alpha1 * dt) * dt);
    k.inv_dt = 1.0 / dt;
    k.inv_dt2 = 1.0 / (dt * dt);
    k.inv_m = 1.0 / mass;
    k.mass = mass;
    k.drop = 1.0 / (1.0 + alpha1 * dt);
    return k;
}

/* physical.make_row: the row of one barrier from the relative positions at the last tick
 * (back), now (e) and after a coasting step (f); u_bound is the U of the reach sphere's
 * bound. */
static void
make_row(const Consts *k, int kind, const double size[3], double radius, const double back[3],
         const double e[3], const double f[3], double u_bound, PhysRow *row)
{
    const double h = phys_barrier(kind, size, radius, e[0], e[1], e[2]);
    const double h_prev = phys_barrier(kind, size, radius, back[0], back[1], back[2]);
    const double psi = (h - h_prev) * k->inv_dt + k->alpha1 * h;
    double n[3];
    double g_c = barrier_and_gradient(kind, size, radius, f, n);
    if (kind == KIND_INSIDE) { /* R - ||x|| is concave: its tangent is not a lower bound */
        const double d_c = size[0] - g_c;
        const double step = k->dt * k->dt * u_bound * k->inv_m;
        g_c = g_c - (d_c > 1e-12 ? step * step / (2.0 * d_c) : step);
    }
    row->b = k->k_psi * (k->lam * psi + h * k->inv_dt) - g_c * k->inv_dt2;
    const double mx = f[0] - e[0], my = f[1] - e[1], mz = f[2] - e[2];
    const double moved = sqrt(mx * mx + my * my + mz * mz);
    row->u_drop = k->mass * (k->alpha1 * h * k->drop - moved * k->inv_dt) * k->inv_dt;
    for (int j = 0; j < 3; j++) {
        row->a[j] = n[j] * k->inv_m;
        row->size[j] = size[j];
        row->e_c[j] = f[j];
    }
    row->h = h;
    row->kind = kind;
    row->radius = radius;
}

static int
same_bits(double a, double b)
{
    return memcmp(&a, &b, sizeof a) == 0;
}

/* physical._offsets in slot `slot`: every sphere's centre relative to the tool point at
 * `yaw` and opening q; computed again only when the slot last held another yaw or q. */
static const double (*offsets_at(Scene *sc, int slot, double yaw, double q))[3]
{
    double(*out)[3] = sc->offsets[slot];
    if (sc->offsets_valid[slot] && same_bits(sc->offsets_yaw[slot], yaw) &&
        same_bits(sc->offsets_q[slot], q))
        return (const double(*)[3])out;
    const double c = cos(yaw), s = sin(yaw);
    for (Py_ssize_t i = 0; i < sc->n_spheres; i++) {
        const double *sp = sc->spheres[i];
        const double x = sp[0] + q * sp[4], y = sp[1] + q * sp[5], z = sp[2] + q * sp[6];
        out[i][0] = c * x - s * y;
        out[i][1] = s * x + c * y;
        out[i][2] = z;
    }
    sc->offsets_valid[slot] = 1;
    sc->offsets_yaw[slot] = yaw;
    sc->offsets_q[slot] = q;
    return (const double(*)[3])out;
}

/* physical._motion, without the offsets (motion_offsets computes them when needed). */
static void
scene_motion(const Scene *sc, double dt, Motion *mo)
{
    const double yaw = sc->yaws[1], yaw_after = sc->yaws[2];
    const double q = sc->opening;
    const double q_before = q - dt * sc->opening_rate, q_after = q + dt * sc->opening_rate;
    double widest = fabs(q);
    widest = fabs(q_before) > widest ? fabs(q_before) : widest;
    widest = fabs(q_after) > widest ? fabs(q_after) : widest;
    const double moving = sc->bound_moving + widest;
    const double bound = sc->bound_fixed > moving ? sc->bound_fixed : moving;
    mo->before = mo->now = mo->after = mo->turned = NULL;
    mo->q_before = q_before;
    mo->q_after = q_after;
    mo->bound = bound;
    mo->sweep = fabs(yaw_after - yaw) * bound + fabs(q_after - q);
    mo->turned_on = yaw_after != yaw && sc->n_spheres > 0;
}

/* _Motion's before, now, after (and turned, with need_turned) offsets, once per Motion. */
static void
motion_offsets(Scene *sc, Motion *mo, int need_turned)
{
    if (mo->now == NULL) {
        mo->before = offsets_at(sc, OFF_BEFORE, sc->yaws[0], mo->q_before);
        mo->now = offsets_at(sc, OFF_NOW, sc->yaws[1], sc->opening);
        mo->after = offsets_at(sc, OFF_AFTER, sc->yaws[2], mo->q_after);
    }
    if (need_turned && mo->turned == NULL)
        mo->turned = offsets_at(sc, OFF_TURNED, sc->yaws[2], sc->opening);
}

/* The lowest point of the spheres below the tool point (min_k s_k,z - rho_k) at the last
 * tick, now and at the next tick (_limits' `lowest` before the table's height): s_k,z is
 * b_k,z + q d_k,z whatever the yaw, so the offsets are not needed. */
static void
lowest_points(Scene *sc, const Motion *mo, double z[3])
{
    const double qs[3] = {mo->q_before, sc->opening, mo->q_after};
    if (!(sc->lowest_valid && same_bits(sc->lowest_q[0], qs[0]) &&
          same_bits(sc->lowest_q[1], qs[1]) && same_bits(sc->lowest_q[2], qs[2]))) {
        double low[3] = {INFINITY, INFINITY, INFINITY};
        int exact = isfinite(qs[0]) && isfinite(qs[1]) && isfinite(qs[2]);
        if (exact) { /* the spheres that do not rise with the opening are looked at once */
            for (int t = 0; t < 3; t++)
                low[t] = sc->lowest_fixed;
            for (Py_ssize_t r = 0; r < sc->n_rising; r++) {
                const double *sp = sc->spheres[sc->rising[r]];
                for (int t = 0; t < 3; t++) {
                    const double bottom = sp[2] + qs[t] * sp[6] - sp[3];
                    low[t] = bottom < low[t] ? bottom : low[t];
                }
            }
            /* the smallest value in another order: the same float, but a zero's sign */
            exact = low[0] != 0.0 && low[1] != 0.0 && low[2] != 0.0;
        }
        if (!exact) { /* every sphere in order, as the Python */
            low[0] = low[1] = low[2] = INFINITY;
            for (Py_ssize_t i = 0; i < sc->n_spheres; i++) {
                const double *sp = sc->spheres[i];
                for (int t = 0; t < 3; t++) {
                    const double bottom = sp[2] + qs[t] * sp[6] - sp[3];
                    low[t] = bottom < low[t] ? bottom : low[t];
                }
            }
        }
        memcpy(sc->lowest_q, qs, sizeof qs);
        memcpy(sc->lowest_z, low, sizeof low);
        sc->lowest_valid = 1;
    }
    memcpy(z, sc->lowest_z, sizeof sc->lowest_z);
}

/* physical._expand: append object j's rows, one per sphere (not the fingers' while the object
 * is between the pads); returns whether the yaw's turn would bring a sphere within YAW_GUARD
 * of it closer (check_turn: motion.turned is not empty). Updates the object's `between`. */
static int
phys_expand(KernelObject *k, Py_ssize_t j, Motion *mo, int check_turn)
{
    Scene *sc = &k->sc;
    const Consts *pc = &k->pc;
    const double dt = pc->dt, clearance = k->cfg.clearance;
    const double px = k->p[0], py = k->p[1], pz = k->p[2];
    const double vx = k->v[0], vy = k->v[1], vz = k->v[2];
    const double cx = sc->centers[j][0], cy = sc->centers[j][1], cz = sc->centers[j][2];
    const double wx = sc->velocities[j][0], wy = sc->velocities[j][1], wz = sc->velocities[j][2];
    const double ax = sc->accelerations[j][0], ay = sc->accelerations[j][1],
                 az = sc->accelerations[j][2];
    const int kind = sc->kinds[j];
    const double *size = sc->sizes[j];
    /* the object's centre at the last tick and, predicted, at the next */
    const double bx_ = cx - dt * wx, by_ = cy - dt * wy, bz_ = cz - dt * wz;
    const double nx_ = cx + dt * (wx + dt * ax);
    const double ny_ = cy + dt * (wy + dt * ay);
    const double nz_ = cz + dt * (wz + dt * az);
    /* between the finger pads? (the centre in the yaw-0 frame, relative to the tool point) */
    const double yaw = sc->yaws[1];
    const double c = cos(yaw), s = sin(yaw);
    const double rx = cx - px, ry = cy - py, rz = cz - pz;
    const double lx = c * rx + s * ry, ly = c * ry - s * rx;
    const double gx = sc->gap[0], gz_low = sc->gap[1], gz_high = sc->gap[2];
    /* a ball overlapping the pads' width or ends */
    const double extent = kind == KIND_SPHERE ? size[0] : 0.0;
    const int in_gap = fabs(lx) <= gx + extent && fabs(ly) <= sc->opening &&
                       gz_low - extent <= rz && rz <= gz_high + extent;
    /* and it stays so, once there, until no finger is within its clearance of it */
    const int between = in_gap || sc->between[j];
    int blocked = 0, touching = 0;
    const double back_px = px - dt * vx, back_py = py - dt * vy, back_pz = pz - dt * vz;
    const double next_px = px + dt * vx, next_py = py + dt * vy, next_pz = pz + dt * vz;
    motion_offsets(sc, mo, check_turn);
    for (Py_ssize_t i = 0; i < sc->n_spheres; i++) {
        const int finger = sc->moving[i];
        if (finger && in_gap)
            continue;
        const double *sb = mo->before[i], *sn = mo->now[i], *sa = mo->after[i];
        const double e[3] = {px - (cx - sn[0]), py - (cy - sn[1]), pz - (cz - sn[2])};
        const double radius = sc->spheres[i][3] + clearance;
        if (finger && between) { /* only its h is looked at: make_row's */
            touching = touching || phys_barrier(kind, size, radius, e[0], e[1], e[2]) < 0.0;
            continue;
        }
        const double back[3] = {back_px - (bx_ - sb[0]), back_py - (by_ - sb[1]),
                                back_pz - (bz_ - sb[2])};
        const double f[3] = {next_px - (nx_ - sa[0]), next_py - (ny_ - sa[1]),
                             next_pz - (nz_ - sa[2])};
        PhysRow *row = &k->prow[k->n_prow++];
        make_row(pc, kind, size, radius, back, e, f, 0.0, row);
        if (check_turn && row->h < YAW_GUARD && !blocked) {
            const double *t = mo->turned[i];
            const double turned = phys_barrier(kind, size, row->radius, e[0] + (t[0] - sn[0]),
                                               e[1] + (t[1] - sn[1]), e[2] + (t[2] - sn[2]));
            blocked = turned < row->h;
        }
    }
    sc->between[j] = in_gap || touching;
    return blocked;
}

/* physical._objects: the rows of the objects near enough (the others into skipped, with
 * their u_drop), from an empty tick; returns whether the yaw's turn must stop. */
static int
phys_objects(KernelObject *k, double u_bound, Motion *mo)
{
    Scene *sc = &k->sc;
    const Consts *pc = &k->pc;
    const double dt = pc->dt, clearance = k->cfg.clearance;
    const double px = k->p[0], py = k->p[1], pz = k->p[2];
    const double vx = k->v[0], vy = k->v[1], vz = k->v[2];
    int blocked = 0;
    k->n_prow = 0;
    k->n_skipped = 0;
    for (Py_ssize_t j = 0; j < sc->m; j++) {
        if (!sc->enabled[j])
            continue;
        const double *c = sc->centers[j], *w = sc->velocities[j], *a = sc->accelerations[j];
        const double h_bound =
            phys_distance(sc->kinds[j], sc->sizes[j], px - c[0], py - c[1], pz - c[2]) -
            mo->bound - clearance;
        const double mx = dt * (vx - w[0]) - dt * dt * a[0];
        const double my = dt * (vy - w[1]) - dt * dt * a[1];
        const double mz = dt * (vz - w[2]) - dt * dt * a[2];
        const double moved = sqrt(mx * mx + my * my + mz * mz) + mo->sweep;
        const double u_drop =
            pc->mass * (pc->alpha1 * h_bound * pc->drop - moved * pc->inv_dt) * pc->inv_dt;
        if (u_drop >= u_bound && h_bound >= YAW_GUARD) {
            k->skipped[k->n_skipped].j = j;
            k->skipped[k->n_skipped].u_drop = u_drop;
            k->n_skipped++;
            sc->between[j] = 0; /* too far for a finger to touch it */
            continue;
        }
        blocked = phys_expand(k, j, mo, mo->turned_on) || blocked;
    }
    return blocked;
}

/* physical._reach_row: the reach sphere's row, for inputs up to u_bound [N]. */
static void
reach_row(KernelObject *k, double u_bound, PhysRow *row)
{
    const Scene *sc = &k->sc;
    const double dt = k->pc.dt;
    const double *p = k->p, *v = k->v;
    const double cx = sc->reach_center[0], cy = sc->reach_center[1], cz = sc->reach_center[2];
    const double size[3] = {sc->reach_radius, 0.0, 0.0};
    const double back[3] = {p[0] - dt * v[0] - cx, p[1] - dt * v[1] - cy, p[2] - dt * v[2] - cz};
    const double e[3] = {p[0] - cx, p[1] - cy, p[2] - cz};
    const double f[3] = {p[0] + dt * v[0] - cx, p[1] + dt * v[1] - cy, p[2] + dt * v[2] - cz};
    make_row(&k->pc, KIND_INSIDE, size, 0.0, back, e, f, u_bound, row);
}

/* physical._limits: append the rows of the table (the lowest sphere above it), of the
 * workspace box's finite faces (axis by axis, low then high) and of the reach sphere. */
static void
phys_limits(KernelObject *k, const Motion *mo)
{
    Scene *sc = &k->sc;
    const double dt = k->pc.dt, clearance = k->cfg.clearance;
    const double px = k->p[0], py = k->p[1], pz = k->p[2];
    const double vx = k->v[0], vy = k->v[1], vz = k->v[2];
    const double p[3] = {px, py, pz};
    const double back[3] = {px - dt * vx, py - dt * vy, pz - dt * vz};
    const double after[3] = {px + dt * vx, py + dt * vy, pz + dt * vz};
    k->reach_row = -1;
    if (sc->table > -INFINITY && sc->n_spheres > 0) {
        double z[3], lowest[3];
        lowest_points(sc, mo, z);
        for (int t = 0; t < 3; t++)
            lowest[t] = sc->table + clearance - z[t];
        static const double up[3] = {0.0, 0.0, 1.0};
        const double b3[3] = {back[0], back[1], back[2] - lowest[0]};
        const double e3[3] = {px, py, pz - lowest[1]};
        const double f3[3] = {after[0], after[1], after[2] - lowest[2]};
        make_row(&k->pc, KIND_PLANE, up, 0.0, b3, e3, f3, 0.0, &k->prow[k->n_prow++]);
    }
    for (int axis = 0; axis < 3; axis++) {
        for (int side = 0; side < 2; side++) {
            const double bound = side == 0 ? sc->low[axis] : sc->high[axis];
            if (!isfinite(bound))
                continue;
            double normal[3] = {0.0, 0.0, 0.0}, b3[3], e3[3], f3[3];
            normal[axis] = side == 0 ? 1.0 : -1.0;
            memcpy(b3, back, sizeof b3); /* _shifted: the position relative to the face */
            memcpy(e3, p, sizeof e3);
            memcpy(f3, after, sizeof f3);
            b3[axis] = b3[axis] - bound;
            e3[axis] = e3[axis] - bound;
            f3[axis] = f3[axis] - bound;
            make_row(&k->pc, KIND_PLANE, normal, 0.0, b3, e3, f3, 0.0, &k->prow[k->n_prow++]);
        }
    }
    if (sc->reach_radius < INFINITY) {
        k->reach_row = k->n_prow;
        reach_row(k, 0.0, &k->prow[k->n_prow++]); /* the tangent plane: bound_reach */
    }
}

/* physical.tick: the physical rows of a tick at the proxy's state for inputs up to u_bound
 * [N] into k->prow, k->skipped and k->yaw_blocked. May stop the yaw's turn: then the
 * scene's next yaw is set to the current one. */
static void
phys_tick(KernelObject *k, double u_bound)
{
    Scene *sc = &k->sc;
    Motion mo;
    scene_motion(sc, k->pc.dt, &mo);
    int blocked = 0;
    if (mo.turned_on) {
        blocked = phys_objects(k, u_bound, &mo);
        if (blocked) { /* the turn of this tick stops: the spheres stay as they are */
            sc->yaws[2] = sc->yaws[1];
            scene_motion(sc, k->pc.dt, &mo);
        }
    }
    if (!mo.turned_on)
        phys_objects(k, u_bound, &mo);
    phys_limits(k, &mo);
    k->yaw_blocked = blocked;
    k->reach_bound = 0.0;
}

/* physical.grow: bring the tick up to inputs of u_bound [N]: expand the skipped objects it
 * reaches (their rows after the others). */
static void
phys_grow(KernelObject *k, double u_bound)
{
    Motion mo;
    scene_motion(&k->sc, k->pc.dt, &mo);
    Py_ssize_t keep = 0;
    for (Py_ssize_t s = 0; s < k->n_skipped; s++) {
        const Skipped skipped = k->skipped[s];
        if (skipped.u_drop < u_bound)
            phys_expand(k, skipped.j, &mo, 0);
        else
            k->skipped[keep++] = skipped;
    }
    k->n_skipped = keep;
}

/* physical.bound_reach: rebuild the tick's reach row for inputs up to u_bound [N] (it starts
 * as the tangent plane, U 0). */
static void
phys_bound_reach(KernelObject *k, double u_bound)
{
    k->reach_bound = u_bound;
    if (k->reach_row >= 0)
        reach_row(k, u_bound, &k->prow[k->reach_row]);
}

/* kernel._has_reach: whether the reach sphere's row is among the n_in rows in force. */
static int
has_reach(const KernelObject *k, Py_ssize_t n_in)
{
    for (Py_ssize_t i = 0; i < n_in; i++) {
        if (k->prow[k->in_force[i]].kind == KIND_INSIDE)
            return 1;
    }
    return 0;
}

/* IntentionState.update for boundary bd: phases, confidence (eqs. 18-19) and, if adapt, the
 * adaptation of Delta h (eqs. 20-21); it grows back by min(k, room) (INFINITY: k). */
static void
update_intention(BoundaryState *bd, double dt, int adapt, double room)
{
    const int now = bd->interaction;
    if (now != bd->growing) { /* phase switch */
        bd->growing = now;
        bd->c0 = bd->confidence;
        bd->t = 0.0;
    }
    const double t = bd->t = bd->t + dt;
    double c;
    if (now)
        c = bd->confidence = (1.0 - bd->c0) * (1.0 - exp(-bd->growth_rate * t)) + bd->c0; /* (18) */
    else
        /* (19); 0 stays 0 (a boundary never interacted with): no exp */
        c = bd->confidence = bd->c0 == 0.0 ? 0.0 : bd->c0 * exp(-bd->decay_rate * t);
    if (!adapt)
        return;
    double value;
    if (c >= bd->c2) /* (20) */
        value = bd->delta_h + bd->learning_gain;
    else if (c <= bd->c1)
        value = bd->delta_h - (room >= bd->learning_gain ? bd->learning_gain : room);
    else
        return;
    value = bd->delta_h_min > value ? bd->delta_h_min : value; /* (21) */
    bd->delta_h = bd->delta_h_max < value ? bd->delta_h_max : value;
}

/* PyKernel._finish, the rest of a tick once the safe input u_safe is known: integration
 * (eq. 9), the n_in physical rows in force (k->in_force) at the new state, Events 1-4 at
 * the new state (eqs. 14-17), confidence and Delta h (18-21), the result tuple. */
static PyObject *
finish_tick(KernelObject *k, const double u_safe[3], PyObject *solve_path, int qp_ok,
            Py_ssize_t n_in, int yaw_blocked)
{
    const double dt = k->dt, s = dt / k->cfg.proxy_mass;
    const double *u_no = k->u_nominal;
    k->pending = 0;

    /* Semi-implicit Euler, eq. (9). */
    double p0[3], v0[3];
    memcpy(p0, k->p, sizeof p0);
    memcpy(v0, k->v, sizeof v0);
    for (int j = 0; j < 3; j++) {
        k->v[j] = v0[j] + s * u_safe[j];
        k->p[j] = p0[j] + dt * k->v[j];
    }
    const double *p = k->p;

    /* The physical rows in force: the smallest barrier at the new state, and whether one
     * holds with equality. Each row's relative position moved from the coasting one by d. */
    double margin = INFINITY;
    int active = 0;
    if (n_in > 0) {
        const double dx = p[0] - (p0[0] + dt * v0[0]);
        const double dy = p[1] - (p0[1] + dt * v0[1]);
        const double dz = p[2] - (p0[2] + dt * v0[2]);
        const double ux = u_safe[0], uy = u_safe[1], uz = u_safe[2];
        for (Py_ssize_t i = 0; i < n_in; i++) {
            const PhysRow *row = &k->prow[k->in_force[i]];
            const double h = phys_barrier(row->kind, row->size, row->radius, row->e_c[0] + dx,
                                          row->e_c[1] + dy, row->e_c[2] + dz);
            margin = h < margin ? h : margin;
            if (!active) {
                const double slack = row->a[0] * ux + row->a[1] * uy + row->a[2] * uz - row->b;
                active = slack <= ACTIVE_TOL * (1.0 + fabs(row->b));
            }
        }
    }

    /* h~ at the new position, with this tick's radii. */
    for (Py_ssize_t i = 0; i < k->n; i++) {
        BoundaryState *bd = &k->bd[i];
        const double dx = p[0] - bd->c[0], dy = p[1] - bd->c[1], dz = p[2] - bd->c[2];
        bd->h_new = sqrt(dx * dx + dy * dy + dz * dz) - bd->radius;
    }

    /* intention.lowpass3 on u_no and u_p, every tick (a switch finds them settled); with
     * lowpass-hysteresis, Events 3-4 are evaluated on them. */
    const double g = k->event_gain;
    for (int j = 0; j < 3; j++) {
        k->u_no_lowpass[j] = k->u_no_lowpass[j] + g * (u_no[j] - k->u_no_lowpass[j]);
        k->u_p_lowpass[j] = k->u_p_lowpass[j] + g * (u_safe[j] - k->u_p_lowpass[j]);
    }
    for (Py_ssize_t i = 0; i < k->n; i++) {
        BoundaryState *bd = &k->bd[i];
        bd->h_lowpass = k->h_lowpass_started ? bd->h_lowpass + g * (bd->h_new - bd->h_lowpass)
                                             : bd->h_new;
    }
    k->h_lowpass_started = 1;
    const int filtered = k->cfg.intention_filter == FILTER_LOWPASS_HYSTERESIS;
    const double *u_n = filtered ? k->u_no_lowpass : u_no;
    const double *u_s = filtered ? k->u_p_lowpass : u_safe;

    /* intention.detect: E1 (14), E3 (16), E4 (17) with rho = u_p . u_no / ||u_no||^2. */
    int e1 = 1;
    if (k->has_follower) {
        const double gx = p[0] - k->p_follower[0], gy = p[1] - k->p_follower[1],
                     gz = p[2] - k->p_follower[2];
        e1 = gx * gx + gy * gy + gz * gz <= k->cfg.p_ref * k->cfg.p_ref;
    }
    const double norm2 = u_n[0] * u_n[0] + u_n[1] * u_n[1] + u_n[2] * u_n[2];
    const double rho =
        norm2 > 0.0 ? (u_s[0] * u_n[0] + u_s[1] * u_n[1] + u_s[2] * u_n[2]) / norm2 : 1.0;
    int e3 = norm2 >= k->cfg.u_ref1 * k->cfg.u_ref1;
    if (filtered) { /* and on this tick's u_no: E3 ends with the operator's pull */
        const double raw2 = u_no[0] * u_no[0] + u_no[1] * u_no[1] + u_no[2] * u_no[2];
        e3 = e3 && raw2 >= k->cfg.u_ref1 * k->cfg.u_ref1;
    }
    const int e4 = rho <= k->cfg.u_ref2;

    /* E2 (15), held while h~ or h~ low-passed <= h_release with lowpass-hysteresis, and the
     * transient intention per boundary; a disabled boundary is never interacted with. Then the
     * quantification and adaptation. */
    const int adapt = k->cfg.method == METHOD_IA_ACBF;
    const double k_room = 1.0 / (k->cfg.alpha1 * dt);
    int changed = 0;
    for (Py_ssize_t i = 0; i < k->n; i++) {
        BoundaryState *bd = &k->bd[i];
        if (filtered)
            bd->e2 = bd->h_new <= k->cfg.h_ref ||
                     (bd->e2 && (bd->h_new <= k->h_release || bd->h_lowpass <= k->h_release));
        else
            bd->e2 = bd->h_new <= k->cfg.h_ref;
        bd->interaction = e1 && e3 && e4 && bd->e2 && bd->enabled;
        if (filtered && bd->interaction) { /* ours: and the operator points inside the
                                              * boundary's plane (kernel.py _points_inside) */
            const double *r = k->has_p_ref_prev ? k->p_ref_prev : p;
            const double dx = p[0] - bd->c[0], dy = p[1] - bd->c[1], dz = p[2] - bd->c[2];
            const double along =
                (r[0] - bd->c[0]) * dx + (r[1] - bd->c[1]) * dy + (r[2] - bd->c[2]) * dz;
            bd->interaction = along < bd->radius * sqrt(dx * dx + dy * dy + dz * dz);
        }
        double room = INFINITY; /* recovery `safe`: h~ >= 0 and psi / alpha1 >= 0 kept */
        if (k->cfg.recovery == RECOVERY_SAFE) {
            const double psi_room = bd->h_new + (bd->h_new - bd->h_tilde) * k_room;
            const double r = bd->h_new < psi_room ? bd->h_new : psi_room;
            room = r > 0.0 ? r : 0.0;
        }
        update_intention(bd, dt, adapt, room);
        changed |= bd->delta_h != bd->delta_h_start;
    }
    if (changed) { /* report h~ with the boundary as it now is */
        for (Py_ssize_t i = 0; i < k->n; i++) {
            BoundaryState *bd = &k->bd[i];
            bd->h_new = bd->h_new + bd->delta_h - bd->delta_h_start;
        }
    }

    /* The result tuple, item by item (RESULT_FIELDS). */
    PyObject *result = PyTuple_New(N_RESULT), *item;
    if (result == NULL)
        return NULL;
#define PUT(index, expr)                                                                   \
    do {                                                                                   \
        if ((item = (expr)) == NULL) {                                                     \
            Py_DECREF(result); /* the items not set yet are NULL: fine for the dealloc */ \
            return NULL;                                                                   \
        }                                                                                  \
        PyTuple_SET_ITEM(result, (index), item);                                           \
    } while (0)
    PUT(R_U_NOMINAL, floats_of(u_no, 3, 0));
    PUT(R_U_SAFE, floats_of(u_safe, 3, 0));
    PUT(R_POSITION, floats_of(k->p, 3, 0));
    PUT(R_VELOCITY, floats_of(k->v, 3, 0));
    PUT(R_H_TILDE, BOUNDARY_DOUBLES(k, h_new));
    PUT(R_CONFIDENCE, CACHED_DOUBLES(k, confidence, &k->last_confidence));
    PUT(R_DELTA_H, CACHED_DOUBLES(k, delta_h, &k->last_delta_h));
    PUT(R_INTERACTION, BOUNDARY_FLAGS(k, interaction));
    PUT(R_E1, PyBool_FromLong(e1));
    PUT(R_E2, BOUNDARY_FLAGS(k, e2));
    PUT(R_E3, PyBool_FromLong(e3));
    PUT(R_E4, PyBool_FromLong(e4));
    PUT(R_RHO, PyFloat_FromDouble(rho));
    PUT(R_QP_OK, PyBool_FromLong(qp_ok));
    PUT(R_SOLVE_PATH, Py_NewRef(solve_path));
    PUT(R_PHYSICAL_MARGIN, PyFloat_FromDouble(margin));
    PUT(R_PHYSICAL_ACTIVE, PyBool_FromLong(active));
    PUT(R_YAW_BLOCKED, PyBool_FromLong(yaw_blocked));
#undef PUT
    return result;
}

static double
norm3(const double u[3])
{
    return sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
}

/* The path name of a solve_without_osqp answer: free_path when the target needed no change. */
static PyObject *
path_name(const KernelObject *k, int path, PyObject *free_path)
{
    return path == PATH_FREE          ? free_path
           : path == PATH_CLOSED_FORM ? k->path_closed_form
                                      : k->path_active_set;
}

/* Leave the tick pending for the caller (PyKernel._Solve): the projection of target on
 * k->rows[0..n_rows), of which [0..n_base) the base rows. Returns None (a new reference). */
static PyObject *
leave_pending(KernelObject *k, const double target[3], Py_ssize_t n_base, Py_ssize_t n_rows,
              int box, PyObject *free_path, int physical, double u_bound, Py_ssize_t n_in,
              int method)
{
    k->pending = 1;
    k->pending_method = method;
    k->pending_box = box;
    k->pending_physical = physical;
    memcpy(k->target, target, sizeof k->target);
    k->u_bound = u_bound;
    k->n_base = n_base;
    k->n_rows = n_rows;
    k->n_in_force = n_in;
    Py_XSETREF(k->free_path, Py_NewRef(free_path));
    Py_RETURN_NONE;
}

/* PyKernel._settle: project target on the n_base rows k->rows[0..n_base) and the physical
 * rows in force, growing the bound U until the answer is within it (physical.py's
 * docstring), and finish the tick; None when OSQP must decide (pending). box: the u_max box
 * applies. found: resumed from finish, with the physical tick in k and its U u_bound. */
static PyObject *
settle(KernelObject *k, const double target_in[3], Py_ssize_t n_base, int box,
       PyObject *free_path, int found, double u_bound)
{
    double target[3], u[3];
    memcpy(target, target_in, sizeof target);
    const int use_box = box && k->cfg.has_u_max;
    if (!k->cfg.physical_barriers) {
        if (n_base == 0 && !use_box)
            return finish_tick(k, target, free_path, 1, 0, 0);
        const int path = solve_without_osqp(k, target, k->rows, n_base, use_box, u);
        if (path == PATH_SOLVER)
            return leave_pending(k, target, n_base, n_base, box, free_path, 0, 0.0, 0, 0);
        return finish_tick(k, u, path_name(k, path, free_path), 1, 0, 0);
    }
    if (!found) {
        u_bound = norm3(target);
        phys_tick(k, u_bound);
    }
    for (;;) {
        Py_ssize_t m = n_base, n_in = 0;
        for (Py_ssize_t i = 0; i < k->n_prow; i++) { /* the rows in force, in order */
            const PhysRow *row = &k->prow[i];
            if (!(row->u_drop < u_bound))
                continue;
            k->in_force[n_in++] = i;
            memcpy(k->rows[m].a, row->a, sizeof row->a);
            k->rows[m].b = row->b;
            m++;
        }
        PyObject *path;
        if (m == 0 && !use_box) {
            memcpy(u, target, sizeof u);
            path = free_path;
        }
        else {
            const int solved = solve_without_osqp(k, target, k->rows, m, use_box, u);
            if (solved == PATH_SOLVER)
                return leave_pending(k, target, n_base, m, box, free_path, 1, u_bound, n_in, 0);
            path = path_name(k, solved, free_path);
        }
        const double size = norm3(u);
        if (size > u_bound) { /* rows may join: project again */
            u_bound = size * U_GROWTH;
            phys_grow(k, u_bound);
        }
        else if (size > k->reach_bound && has_reach(k, n_in))
            phys_bound_reach(k, size * U_GROWTH);
        else /* NaN too: no U holds it, growing would never end */
            return finish_tick(k, u, path, 1, n_in, k->yaw_blocked);
    }
}

/* -- the physical barriers' scratch --------------------------------------------------------- */

/* The scratch of a tick's physical rows for n_spheres spheres and m objects: capacity
 * n_spheres * m + N_LIMIT_ROWS rows, the in-force indices, the QP's n + capacity rows. */
typedef struct {
    Py_ssize_t capacity;
    PhysRow *prow;
    Py_ssize_t *in_force;
    Row *rows;
} Scratch;

/* Allocate a Scratch; 0, or -1 with MemoryError (nothing allocated). */
static int
scratch_new(Py_ssize_t n, Py_ssize_t n_spheres, Py_ssize_t m, Scratch *out)
{
    const Py_ssize_t big = PY_SSIZE_T_MAX / (Py_ssize_t)sizeof(PhysRow) / 2;
    if (m > 0 && n_spheres > (big - N_LIMIT_ROWS - n) / m) {
        PyErr_NoMemory();
        return -1;
    }
    out->capacity = n_spheres * m + N_LIMIT_ROWS;
    out->prow = PyMem_Calloc(out->capacity, sizeof(PhysRow));
    out->in_force = PyMem_Calloc(out->capacity, sizeof(Py_ssize_t));
    out->rows = PyMem_Calloc(n + out->capacity, sizeof(Row));
    if (out->prow == NULL || out->in_force == NULL || out->rows == NULL) {
        PyMem_Free(out->prow);
        PyMem_Free(out->in_force);
        PyMem_Free(out->rows);
        PyErr_NoMemory();
        return -1;
    }
    return 0;
}

/* The kernel's scratch replaced by s (the old one freed); the tick in progress is dropped. */
static void
scratch_swap(KernelObject *k, Scratch *s)
{
    PyMem_Free(k->prow);
    PyMem_Free(k->in_force);
    PyMem_Free(k->rows);
    k->capacity = s->capacity;
    k->prow = s->prow;
    k->in_force = s->in_force;
    k->rows = s->rows;
    k->n_prow = k->n_skipped = k->n_in_force = 0;
    k->reach_row = -1;
    k->pending = 0;
}

/* -- the Kernel type --------------------------------------------------------------------- */

static PyObject *
Kernel_new(PyTypeObject *type, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"r0", "dt", NULL};
    PyObject *r0_obj;
    double dt;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "Od:Kernel", kwlist, &r0_obj, &dt))
        return NULL;
    if (!(isfinite(dt) && dt > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "dt must be a positive number");
        return NULL;
    }
    Py_ssize_t n = PySequence_Length(r0_obj);
    if (n < 0)
        return NULL;
    double *r0 = PyMem_Calloc(n > 0 ? n : 1, sizeof(double));
    if (r0 == NULL)
        return PyErr_NoMemory();
    if (read_doubles(r0_obj, n, r0, "r0") < 0) {
        PyMem_Free(r0);
        return NULL;
    }
    KernelObject *self = (KernelObject *)type->tp_alloc(type, 0); /* zeroed */
    if (self == NULL) {
        PyMem_Free(r0);
        return NULL;
    }
    self->n = n;
    self->dt = dt;
    self->bd = PyMem_Calloc(n > 0 ? n : 1, sizeof(BoundaryState));
    self->path_free = PyUnicode_InternFromString("free");
    self->path_closed_form = PyUnicode_InternFromString("closed-form");
    self->path_active_set = PyUnicode_InternFromString("active-set");
    self->path_method = PyUnicode_InternFromString("method");
    Scratch scratch;
    if (self->bd == NULL || self->path_free == NULL || self->path_closed_form == NULL ||
        self->path_active_set == NULL || self->path_method == NULL ||
        scratch_new(n, 0, 0, &scratch) < 0) {
        PyMem_Free(r0);
        Py_DECREF(self); /* Kernel_dealloc frees what was allocated */
        return PyErr_Occurred() ? NULL : PyErr_NoMemory();
    }
    scratch_swap(self, &scratch);
    self->free_path = Py_NewRef(self->path_free);
    /* physical.Scene(): no spheres, no objects, no table, an open workspace, no reach */
    Scene *sc = &self->sc;
    sc->bound_fixed = sc->bound_moving = -INFINITY;
    sc->table = -INFINITY;
    for (int j = 0; j < 3; j++) {
        sc->low[j] = -INFINITY;
        sc->high[j] = INFINITY;
    }
    sc->reach_radius = INFINITY;
    for (Py_ssize_t i = 0; i < n; i++) {
        self->bd[i].r0 = r0[i];
        self->bd[i].radius = r0[i];
        self->bd[i].enabled = 1;
    }
    PyMem_Free(r0);
    return (PyObject *)self;
}

static void
Kernel_dealloc(KernelObject *self)
{
    PyMem_Free(self->bd);
    PyMem_Free(self->rows);
    PyMem_Free(self->prow);
    PyMem_Free(self->in_force);
    PyMem_Free(self->skipped);
    Scene *sc = &self->sc;
    PyMem_Free(sc->spheres);
    PyMem_Free(sc->moving);
    PyMem_Free(sc->offsets[0]); /* one block for every slot */
    PyMem_Free(sc->rising);
    PyMem_Free(sc->kinds);
    PyMem_Free(sc->sizes);
    PyMem_Free(sc->enabled);
    PyMem_Free(sc->between);
    Py_XDECREF(self->free_path);
    Py_XDECREF(self->path_free);
    Py_XDECREF(self->path_closed_form);
    Py_XDECREF(self->path_active_set);
    Py_XDECREF(self->path_method);
    Py_XDECREF(self->last_confidence);
    Py_XDECREF(self->last_delta_h);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

PyDoc_STRVAR(configure_doc,
"configure(**config)\n"
"--\n\n"
"Set the SafetyConfig values the tick uses, every name of CONFIG_FIELDS as a keyword\n"
"(barrier_mass, u_max: None allowed). Must be called before the first step.");

/* One keyword argument of configure into its Config member; -1 with an exception set. */
static int
read_config_field(const ConfigField *field, PyObject *value, Config *cfg)
{
    char *at = (char *)cfg + field->offset;
    switch (field->kind) {
    case FIELD_CHOICE: {
        const char *name = PyUnicode_Check(value) ? PyUnicode_AsUTF8(value) : NULL;
        if (name == NULL && PyErr_Occurred())
            return -1;
        for (int m = 0; name != NULL && m < field->n_choices; m++) {
            if (strcmp(name, field->choices[m]) == 0) {
                *(int *)at = m;
                return 0;
            }
        }
        PyObject *allowed = PyUnicode_FromString(field->choices[0]);
        for (int m = 1; allowed != NULL && m < field->n_choices; m++)
            Py_SETREF(allowed, PyUnicode_FromFormat("%U, %s", allowed, field->choices[m]));
        if (allowed != NULL) {
            PyErr_Format(PyExc_ValueError, "%s must be one of %U, got %R", field->name, allowed,
                         value);
            Py_DECREF(allowed);
        }
        return -1;
    }
    case FIELD_FLAG: {
        int flag = PyObject_IsTrue(value);
        if (flag < 0)
            return -1;
        *(int *)at = flag;
        return 0;
    }
    case FIELD_OPTIONAL_DOUBLE:
        *(int *)((char *)cfg + field->has_offset) = value != Py_None;
        if (value == Py_None) {
            *(double *)at = 0.0;
            return 0;
        }
        /* fall through */
    case FIELD_DOUBLE:
        *(double *)at = PyFloat_AsDouble(value);
        return *(double *)at == -1.0 && PyErr_Occurred() ? -1 : 0;
    }
    return 0;
}

static PyObject *
Kernel_configure(KernelObject *self, PyObject *args, PyObject *kwds)
{
    if (PyTuple_GET_SIZE(args) != 0) {
        PyErr_SetString(PyExc_TypeError, "configure() takes keyword arguments only");
        return NULL;
    }
    Py_ssize_t given = kwds == NULL ? 0 : PyDict_GET_SIZE(kwds);
    Config cfg;
    memset(&cfg, 0, sizeof cfg);
    for (Py_ssize_t f = 0; f < N_CONFIG; f++) {
        PyObject *value = kwds == NULL ? NULL : PyDict_GetItemString(kwds, CONFIG[f].name);
        if (value == NULL) {
            PyErr_Format(PyExc_TypeError, "configure() missing keyword argument '%s'",
                         CONFIG[f].name);
            return NULL;
        }
        if (read_config_field(&CONFIG[f], value, &cfg) < 0)
            return NULL;
    }
    if (given != N_CONFIG) { /* a name that is not in CONFIG */
        PyObject *key, *value;
        Py_ssize_t pos = 0;
        while (PyDict_Next(kwds, &pos, &key, &value)) {
            int known = 0;
            for (Py_ssize_t f = 0; f < N_CONFIG && !known; f++)
                known = PyUnicode_Check(key) &&
                        PyUnicode_CompareWithASCIIString(key, CONFIG[f].name) == 0;
            if (!known) {
                PyErr_Format(PyExc_TypeError, "configure() got an unexpected keyword argument %R",
                             key);
                return NULL;
            }
        }
    }
    const double model_mass = cfg.has_barrier_mass ? cfg.barrier_mass : cfg.proxy_mass;
    if (!(isfinite(cfg.proxy_mass) && cfg.proxy_mass > 0.0 && isfinite(model_mass) &&
          model_mass > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "proxy_mass and barrier_mass must be positive numbers");
        return NULL;
    }
    self->cfg = cfg;
    self->model_mass = model_mass;
    self->mff = cfg.reference_acceleration ? cfg.proxy_mass : 0.0;
    self->filter_gain = 1.0 - exp(-2.0 * M_PI * cfg.reference_filter_hz * self->dt);
    self->event_gain = 1.0 - exp(-2.0 * M_PI * cfg.intention_filter_hz * self->dt);
    self->h_release = cfg.h_ref + cfg.h_ref_hysteresis;
    self->pc = phys_consts(self->dt, cfg.alpha1, cfg.alpha2, model_mass);
    self->configured = 1;
    self->pending = 0;
    Py_RETURN_NONE;
}

PyDoc_STRVAR(set_params_doc,
"set_params(growth_rate, decay_rate, learning_gain, c1, c2, delta_h_min, delta_h_max)\n"
"--\n\n"
"The adaptation parameters of eqs. (18)-(21), n values each (AdaptationParams' order).");

static PyObject *
Kernel_set_params(KernelObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    static const char *names[7] = {"growth_rate", "decay_rate", "learning_gain", "c1", "c2",
                                   "delta_h_min", "delta_h_max"};
    static const size_t offsets[7] = {
        offsetof(BoundaryState, growth_rate), offsetof(BoundaryState, decay_rate),
        offsetof(BoundaryState, learning_gain), offsetof(BoundaryState, c1),
        offsetof(BoundaryState, c2), offsetof(BoundaryState, delta_h_min),
        offsetof(BoundaryState, delta_h_max),
    };
    if (nargs != 7) {
        PyErr_Format(PyExc_TypeError, "set_params takes 7 arguments, got %zd", nargs);
        return NULL;
    }
    Py_ssize_t n = self->n;
    double *values = PyMem_Calloc(7 * (n > 0 ? n : 1), sizeof(double));
    if (values == NULL)
        return PyErr_NoMemory();
    for (int f = 0; f < 7; f++) {
        if (read_doubles(args[f], n, values + f * n, names[f]) < 0) {
            PyMem_Free(values);
            return NULL;
        }
    }
    for (int f = 0; f < 7; f++) {
        for (Py_ssize_t i = 0; i < n; i++)
            *(double *)((char *)&self->bd[i] + offsets[f]) = values[f * n + i];
    }
    PyMem_Free(values);
    self->pending = 0;
    Py_RETURN_NONE;
}

PyDoc_STRVAR(set_centers_doc,
"set_centers(centers, velocities, accelerations)\n"
"--\n\n"
"The boundary centres [m], their velocities [m/s] and accelerations [m/s^2]: n 3-vectors\n"
"each.");

static PyObject *
Kernel_set_centers(KernelObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    static const char *names[3] = {"centers", "velocities", "accelerations"};
    if (nargs != 3) {
        PyErr_Format(PyExc_TypeError, "set_centers takes 3 arguments, got %zd", nargs);
        return NULL;
    }
    Py_ssize_t n = self->n;
    double(*values)[3] = PyMem_Calloc(3 * (n > 0 ? n : 1), sizeof(double[3]));
    if (values == NULL)
        return PyErr_NoMemory();
    for (int f = 0; f < 3; f++) {
        if (read_rows3(args[f], n, values + f * n, names[f]) < 0) {
            PyMem_Free(values);
            return NULL;
        }
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        memcpy(self->bd[i].c, values[i], sizeof(double[3]));
        memcpy(self->bd[i].c_dot, values[n + i], sizeof(double[3]));
        memcpy(self->bd[i].c_ddot, values[2 * n + i], sizeof(double[3]));
    }
    PyMem_Free(values);
    self->pending = 0;
    Py_RETURN_NONE;
}

PyDoc_STRVAR(set_enabled_doc,
"set_enabled(flags)\n"
"--\n\n"
"Which boundaries constrain the proxy: n truth values.");

static PyObject *
Kernel_set_enabled(KernelObject *self, PyObject *flags_obj)
{
    PyObject *seq = PySequence_Fast(flags_obj, "flags must be a sequence");
    if (seq == NULL)
        return NULL;
    if (PySequence_Fast_GET_SIZE(seq) != self->n) {
        PyErr_Format(PyExc_ValueError, "flags must have %zd values, got %zd", self->n,
                     PySequence_Fast_GET_SIZE(seq));
        Py_DECREF(seq);
        return NULL;
    }
    int *flags = PyMem_Calloc(self->n > 0 ? self->n : 1, sizeof(int));
    if (flags == NULL) {
        Py_DECREF(seq);
        return PyErr_NoMemory();
    }
    PyObject **items = PySequence_Fast_ITEMS(seq);
    for (Py_ssize_t i = 0; i < self->n; i++) {
        flags[i] = PyObject_IsTrue(items[i]);
        if (flags[i] < 0) {
            PyMem_Free(flags);
            Py_DECREF(seq);
            return NULL;
        }
    }
    for (Py_ssize_t i = 0; i < self->n; i++)
        self->bd[i].enabled = flags[i];
    PyMem_Free(flags);
    Py_DECREF(seq);
    self->pending = 0;
    Py_RETURN_NONE;
}

/* n numbers into the double at `offset` of every BoundaryState (all or nothing). */
static PyObject *
set_boundary_doubles(KernelObject *self, PyObject *values_obj, size_t offset, const char *what)
{
    Py_ssize_t n = self->n;
    double *values = PyMem_Calloc(n > 0 ? n : 1, sizeof(double));
    if (values == NULL)
        return PyErr_NoMemory();
    if (read_doubles(values_obj, n, values, what) < 0) {
        PyMem_Free(values);
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++)
        *(double *)((char *)&self->bd[i] + offset) = values[i];
    PyMem_Free(values);
    self->pending = 0;
    Py_RETURN_NONE;
}

PyDoc_STRVAR(set_r0_doc,
"set_r0(r0)\n"
"--\n\n"
"The initial radii r0 [m], n values (Delta h stays relative to them).");

static PyObject *
Kernel_set_r0(KernelObject *self, PyObject *r0)
{
    return set_boundary_doubles(self, r0, offsetof(BoundaryState, r0), "r0");
}

PyDoc_STRVAR(set_margins_doc,
"set_margins(margins)\n"
"--\n\n"
"The radius growth of every boundary on top of r0 [m], n values.");

static PyObject *
Kernel_set_margins(KernelObject *self, PyObject *margins)
{
    return set_boundary_doubles(self, margins, offsetof(BoundaryState, margin), "margins");
}

PyDoc_STRVAR(set_state_doc,
"set_state(position, velocity)\n"
"--\n\n"
"Overwrite the proxy's position [m] and velocity [m/s].");

static PyObject *
Kernel_set_state(KernelObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double p[3], v[3];
    if (nargs != 2) {
        PyErr_Format(PyExc_TypeError, "set_state takes 2 arguments, got %zd", nargs);
        return NULL;
    }
    if (read_vec3(args[0], p, "position") < 0 || read_vec3(args[1], v, "velocity") < 0)
        return NULL;
    memcpy(self->p, p, sizeof p);
    memcpy(self->v, v, sizeof v);
    self->pending = 0;
    Py_RETURN_NONE;
}

/* kernel._sequence: the items of a sequence (a new reference, PySequence_Fast); NULL with
 * TypeError "<what> must be a sequence" when it is not iterable. */
static PyObject *
sequence_of(PyObject *obj, const char *what)
{
    PyObject *seq = PySequence_Fast(obj, "");
    if (seq == NULL && PyErr_ExceptionMatches(PyExc_TypeError))
        PyErr_Format(PyExc_TypeError, "%s must be a sequence", what);
    return seq;
}

/* kernel._floats: exactly n numbers into out[0..n) (not a sequence: its TypeError). */
static int
read_floats(PyObject *obj, Py_ssize_t n, double *out, const char *what)
{
    PyObject *seq = sequence_of(obj, what);
    if (seq == NULL)
        return -1;
    const int result = read_n_doubles(seq, n, out, what, 1);
    Py_DECREF(seq);
    return result;
}

PyDoc_STRVAR(set_collision_doc,
"set_collision(spheres, gap)\n"
"--\n\n"
"The robot's collision spheres, 7 numbers each (physical.CollisionModel: the centre at\n"
"opening 0 in the yaw-0 frame, the radius, the direction it moves as the gripper opens), and\n"
"the finger pads' gap (3 numbers).");

/* PyKernel.set_collision, with physical.Scene.set_spheres. */
static PyObject *
Kernel_set_collision(KernelObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_Format(PyExc_TypeError, "set_collision takes 2 arguments, got %zd", nargs);
        return NULL;
    }
    PyObject *seq = sequence_of(args[0], "spheres");
    if (seq == NULL)
        return NULL;
    const Py_ssize_t n_spheres = PySequence_Fast_GET_SIZE(seq), size = n_spheres > 0 ? n_spheres : 1;
    double(*spheres)[7] = PyMem_Calloc(size, sizeof(double[7]));
    int *moving = PyMem_Calloc(size, sizeof(int));
    double(*offsets)[3] = PyMem_Calloc(N_OFFSETS * size, sizeof(double[3]));
    Py_ssize_t *rising = PyMem_Calloc(size, sizeof(Py_ssize_t));
    Scratch scratch;
    double gap[3];
    if (spheres == NULL || moving == NULL || offsets == NULL || rising == NULL) {
        PyErr_NoMemory();
        goto fail;
    }
    PyObject **items = PySequence_Fast_ITEMS(seq);
    for (Py_ssize_t i = 0; i < n_spheres; i++) {
        if (read_floats(items[i], 7, spheres[i], "spheres") < 0)
            goto fail;
    }
    if (read_vec3(args[1], gap, "gap") < 0 || scratch_new(self->n, n_spheres, self->sc.m, &scratch) < 0)
        goto fail;
    Py_DECREF(seq);
    Scene *sc = &self->sc;
    PyMem_Free(sc->spheres);
    PyMem_Free(sc->moving);
    PyMem_Free(sc->offsets[0]);
    PyMem_Free(sc->rising);
    sc->n_spheres = n_spheres;
    sc->spheres = spheres;
    sc->moving = moving;
    sc->rising = rising;
    for (int slot = 0; slot < N_OFFSETS; slot++) {
        sc->offsets[slot] = offsets + slot * size;
        sc->offsets_valid[slot] = 0;
    }
    sc->lowest_valid = 0;
    /* b_z + q d_z - rho is b_z - rho for a finite q when d_z is 0, but for the sign of a
     * zero: b_z and rho both 0 (lowest_points) */
    double lowest = INFINITY;
    sc->n_rising = 0;
    for (Py_ssize_t i = 0; i < n_spheres; i++) {
        const double *sp = spheres[i];
        if (sp[6] == 0.0 && !(sp[2] == 0.0 && sp[3] == 0.0)) {
            const double bottom = sp[2] - sp[3];
            lowest = bottom < lowest ? bottom : lowest;
        }
        else
            rising[sc->n_rising++] = i;
    }
    sc->lowest_fixed = lowest;
    memcpy(sc->gap, gap, sizeof gap);
    double fixed = -INFINITY, moves = -INFINITY; /* max ||b_k|| + rho_k [m] */
    for (Py_ssize_t i = 0; i < n_spheres; i++) {
        const double *sp = spheres[i];
        const double reach = sqrt(sp[0] * sp[0] + sp[1] * sp[1] + sp[2] * sp[2]) + sp[3];
        if (sp[4] == 0.0 && sp[5] == 0.0 && sp[6] == 0.0) {
            fixed = reach > fixed ? reach : fixed;
        }
        else {
            moves = reach > moves ? reach : moves;
            moving[i] = 1;
        }
    }
    sc->bound_fixed = fixed;
    sc->bound_moving = moves;
    scratch_swap(self, &scratch);
    self->pending = 0;
    Py_RETURN_NONE;
fail:
    Py_DECREF(seq);
    PyMem_Free(spheres);
    PyMem_Free(moving);
    PyMem_Free(offsets);
    PyMem_Free(rising);
    return NULL;
}

PyDoc_STRVAR(set_objects_doc,
"set_objects(shapes)\n"
"--\n\n"
"The objects' shapes, (kind, sx, sy, sz) each (physical.Obstacle.kernel_shape: kind 0 a\n"
"sphere of radius sx, 1 a box of half extents sx, sy, sz); they start at the origin, at\n"
"rest, enabled.");

static PyObject *
Kernel_set_objects(KernelObject *self, PyObject *shapes)
{
    PyObject *seq = sequence_of(shapes, "shapes");
    if (seq == NULL)
        return NULL;
    const Py_ssize_t m = PySequence_Fast_GET_SIZE(seq), size = m > 0 ? m : 1;
    double(*values)[4] = PyMem_Calloc(size, sizeof(double[4]));
    int *kinds = PyMem_Calloc(size, sizeof(int));
    int *enabled = PyMem_Calloc(size, sizeof(int));
    int *between = PyMem_Calloc(size, sizeof(int));
    double(*block)[3] = PyMem_Calloc(4 * size, sizeof(double[3])); /* sizes, motion */
    Skipped *skipped = PyMem_Calloc(size, sizeof(Skipped));
    Scratch scratch;
    if (values == NULL || kinds == NULL || enabled == NULL || between == NULL || block == NULL ||
        skipped == NULL) {
        PyErr_NoMemory();
        goto fail;
    }
    PyObject **items = PySequence_Fast_ITEMS(seq);
    for (Py_ssize_t j = 0; j < m; j++) {
        if (read_floats(items[j], 4, values[j], "shapes") < 0)
            goto fail;
    }
    for (Py_ssize_t j = 0; j < m; j++) {
        const double kind = values[j][0];
        if (!(kind == (double)KIND_SPHERE || kind == (double)KIND_BOX)) {
            PyObject *value = PyFloat_FromDouble(kind);
            if (value != NULL) {
                PyErr_Format(PyExc_ValueError,
                             "shapes: kind must be 0 (sphere) or 1 (box), got %R", value);
                Py_DECREF(value);
            }
            goto fail;
        }
    }
    if (scratch_new(self->n, self->sc.n_spheres, m, &scratch) < 0)
        goto fail;
    Py_DECREF(seq);
    Scene *sc = &self->sc;
    PyMem_Free(sc->kinds);
    PyMem_Free(sc->enabled);
    PyMem_Free(sc->between);
    PyMem_Free(sc->sizes);
    PyMem_Free(self->skipped);
    sc->m = m;
    sc->kinds = kinds;
    sc->enabled = enabled;
    sc->between = between;
    sc->sizes = block;
    sc->centers = block + size;
    sc->velocities = block + 2 * size;
    sc->accelerations = block + 3 * size;
    self->skipped = skipped;
    for (Py_ssize_t j = 0; j < m; j++) {
        kinds[j] = (int)values[j][0];
        enabled[j] = 1;
        for (int i = 0; i < 3; i++)
            sc->sizes[j][i] = values[j][i + 1];
    }
    PyMem_Free(values);
    scratch_swap(self, &scratch);
    self->pending = 0;
    Py_RETURN_NONE;
fail:
    Py_DECREF(seq);
    PyMem_Free(values);
    PyMem_Free(kinds);
    PyMem_Free(enabled);
    PyMem_Free(between);
    PyMem_Free(block);
    PyMem_Free(skipped);
    return NULL;
}

PyDoc_STRVAR(set_object_centers_doc,
"set_object_centers(centers, velocities, accelerations)\n"
"--\n\n"
"The objects' centres [m], velocities [m/s] and accelerations [m/s^2]: a 3-vector per\n"
"object each.");

static PyObject *
Kernel_set_object_centers(KernelObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    static const char *names[3] = {"centers", "velocities", "accelerations"};
    if (nargs != 3) {
        PyErr_Format(PyExc_TypeError, "set_object_centers takes 3 arguments, got %zd", nargs);
        return NULL;
    }
    Scene *sc = &self->sc;
    const Py_ssize_t m = sc->m;
    double(*values)[3] = PyMem_Calloc(3 * (m > 0 ? m : 1), sizeof(double[3]));
    if (values == NULL)
        return PyErr_NoMemory();
    for (int f = 0; f < 3; f++) {
        if (read_rows3(args[f], m, values + f * m, names[f]) < 0) {
            PyMem_Free(values);
            return NULL;
        }
    }
    if (m != sc->m) { /* a conversion above ran Python code that set other objects */
        PyMem_Free(values);
        PyErr_SetString(PyExc_RuntimeError, "the objects changed while their centres were read");
        return NULL;
    }
    if (m > 0) {
        memcpy(sc->centers, values, m * sizeof(double[3]));
        memcpy(sc->velocities, values + m, m * sizeof(double[3]));
        memcpy(sc->accelerations, values + 2 * m, m * sizeof(double[3]));
    }
    PyMem_Free(values);
    self->pending = 0;
    Py_RETURN_NONE;
}

PyDoc_STRVAR(set_object_enabled_doc,
"set_object_enabled(flags)\n"
"--\n\n"
"Which objects are barriers: one truth value each.");

static PyObject *
Kernel_set_object_enabled(KernelObject *self, PyObject *flags_obj)
{
    PyObject *seq = sequence_of(flags_obj, "flags");
    if (seq == NULL)
        return NULL;
    const Py_ssize_t size = PySequence_Fast_GET_SIZE(seq);
    int *flags = PyMem_Calloc(size > 0 ? size : 1, sizeof(int));
    if (flags == NULL) {
        Py_DECREF(seq);
        return PyErr_NoMemory();
    }
    PyObject **items = PySequence_Fast_ITEMS(seq);
    for (Py_ssize_t i = 0; i < size; i++) { /* every truth value, then the length */
        flags[i] = PyObject_IsTrue(items[i]);
        if (flags[i] < 0) {
            PyMem_Free(flags);
            Py_DECREF(seq);
            return NULL;
        }
    }
    Py_DECREF(seq);
    if (size != self->sc.m) {
        PyErr_Format(PyExc_ValueError, "flags must have %zd values, got %zd", self->sc.m, size);
        PyMem_Free(flags);
        return NULL;
    }
    if (size > 0)
        memcpy(self->sc.enabled, flags, size * sizeof(int));
    PyMem_Free(flags);
    self->pending = 0;
    Py_RETURN_NONE;
}

/* A number as a double (kernel._as_float); -1 with an exception set. */
static int
read_double(PyObject *obj, double *out)
{
    *out = PyFloat_AsDouble(obj);
    return *out == -1.0 && PyErr_Occurred() ? -1 : 0;
}

PyDoc_STRVAR(set_limits_doc,
"set_limits(table, low, high, reach_center, reach_radius)\n"
"--\n\n"
"The table's height (-inf: none), the workspace box's corners and the reach sphere (radius\n"
"inf: none) [m] (physical.Limits.kernel_limits).");

static PyObject *
Kernel_set_limits(KernelObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double table, low[3], high[3], center[3], radius;
    if (nargs != 5) {
        PyErr_Format(PyExc_TypeError, "set_limits takes 5 arguments, got %zd", nargs);
        return NULL;
    }
    if (read_double(args[0], &table) < 0 || read_vec3(args[1], low, "low") < 0 ||
        read_vec3(args[2], high, "high") < 0 || read_vec3(args[3], center, "reach_center") < 0 ||
        read_double(args[4], &radius) < 0)
        return NULL;
    Scene *sc = &self->sc;
    sc->table = table;
    memcpy(sc->low, low, sizeof low);
    memcpy(sc->high, high, sizeof high);
    memcpy(sc->reach_center, center, sizeof center);
    sc->reach_radius = radius;
    self->pending = 0;
    Py_RETURN_NONE;
}

PyDoc_STRVAR(set_hand_doc,
"set_hand(yaw_before, yaw, yaw_after, opening, rate)\n"
"--\n\n"
"The yaw at the last tick, now and at the next [rad], the gripper's opening [m] and its\n"
"rate [m/s].");

static PyObject *
Kernel_set_hand(KernelObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double values[5];
    if (nargs != 5) {
        PyErr_Format(PyExc_TypeError, "set_hand takes 5 arguments, got %zd", nargs);
        return NULL;
    }
    for (int i = 0; i < 5; i++) {
        if (read_double(args[i], &values[i]) < 0)
            return NULL;
    }
    Scene *sc = &self->sc;
    memcpy(sc->yaws, values, sizeof sc->yaws);
    sc->opening = values[3];
    sc->opening_rate = values[4];
    self->pending = 0;
    Py_RETURN_NONE;
}

PyDoc_STRVAR(reset_doc,
"reset(position)\n"
"--\n\n"
"Put the proxy at rest at position [m] and forget the reference history and the\n"
"intention filter's (its low-passed inputs and Event 2's hysteresis).");

static PyObject *
Kernel_reset(KernelObject *self, PyObject *position)
{
    double p[3];
    if (read_vec3(position, p, "position") < 0)
        return NULL;
    memcpy(self->p, p, sizeof p);
    memset(self->v, 0, sizeof self->v);
    self->has_p_ref_prev = 0;
    memset(self->v_ref, 0, sizeof self->v_ref);
    memset(self->a_ref, 0, sizeof self->a_ref);
    memset(self->u_no_lowpass, 0, sizeof self->u_no_lowpass);
    memset(self->u_p_lowpass, 0, sizeof self->u_p_lowpass);
    self->h_lowpass_started = 0;
    for (Py_ssize_t i = 0; i < self->n; i++)
        self->bd[i].e2 = 0;
    self->pending = 0;
    Py_RETURN_NONE;
}

PyDoc_STRVAR(intention_doc,
"intention()\n"
"--\n\n"
"The IntentionState: (growing, c0, t, confidence, delta_h), n values each.");

static PyObject *
Kernel_intention(KernelObject *self, PyObject *Py_UNUSED(ignored))
{
    static const size_t offsets[4] = {
        offsetof(BoundaryState, c0), offsetof(BoundaryState, t),
        offsetof(BoundaryState, confidence), offsetof(BoundaryState, delta_h),
    };
    PyObject *out = PyTuple_New(5), *item;
    if (out == NULL)
        return NULL;
    if ((item = BOUNDARY_FLAGS(self, growing)) == NULL) {
        Py_DECREF(out);
        return NULL;
    }
    PyTuple_SET_ITEM(out, 0, item);
    for (int f = 0; f < 4; f++) {
        if ((item = boundary_doubles(self, offsets[f])) == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyTuple_SET_ITEM(out, f + 1, item);
    }
    return out;
}

PyDoc_STRVAR(set_intention_doc,
"set_intention(growing, c0, t, confidence, delta_h)\n"
"--\n\n"
"Overwrite the IntentionState, n values each.");

static PyObject *
Kernel_set_intention(KernelObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    static const char *names[4] = {"c0", "t", "confidence", "delta_h"};
    static const size_t offsets[4] = {
        offsetof(BoundaryState, c0), offsetof(BoundaryState, t),
        offsetof(BoundaryState, confidence), offsetof(BoundaryState, delta_h),
    };
    if (nargs != 5) {
        PyErr_Format(PyExc_TypeError, "set_intention takes 5 arguments, got %zd", nargs);
        return NULL;
    }
    Py_ssize_t n = self->n, stride = n > 0 ? n : 1;
    double *values = PyMem_Calloc(5 * stride, sizeof(double)); /* growing, then 4 fields */
    if (values == NULL)
        return PyErr_NoMemory();
    int failed = read_doubles(args[0], n, values, "growing") < 0;
    for (int f = 0; f < 4 && !failed; f++)
        failed = read_doubles(args[f + 1], n, values + (f + 1) * stride, names[f]) < 0;
    if (failed) {
        PyMem_Free(values);
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        self->bd[i].growing = values[i] != 0.0;
        for (int f = 0; f < 4; f++)
            *(double *)((char *)&self->bd[i] + offsets[f]) = values[(f + 1) * stride + i];
    }
    PyMem_Free(values);
    self->pending = 0;
    Py_RETURN_NONE;
}

PyDoc_STRVAR(step_doc,
"step(p_reference, p_follower=None)\n"
"--\n\n"
"One tick: the reference filter, the nominal input (eq. 10), the barrier\n"
"rows, and the safe input by method (ia-acbf / cbf: free check, closed-form projection and\n"
"active set; apf: repulsion; none: u_no; external: always pending), projected on the\n"
"physical rows in force (physical_barriers), then finish().\n\n"
"Returns the tick's result tuple, or None when the filter needs OSQP or the braking fallback\n"
"(u_no unsafe and the active set reports infeasible or degenerate rows or leaves the box, or\n"
"non-finite inputs) or the external method's input: read pending() and call finish().");

static PyObject *
Kernel_step(KernelObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double r[3], p_follower[3], v_r[3], a_r[3], u_safe[3];
    if (nargs < 1 || nargs > 2) {
        PyErr_Format(PyExc_TypeError, "step takes 1 or 2 arguments, got %zd", nargs);
        return NULL;
    }
    if (!self->configured) {
        PyErr_SetString(PyExc_RuntimeError, "Kernel.configure must be called before step");
        return NULL;
    }
    if (read_vec3(args[0], r, "p_reference") < 0)
        return NULL;
    int has_follower = nargs == 2 && args[1] != Py_None;
    if (has_follower && read_vec3(args[1], p_follower, "p_follower") < 0)
        return NULL;
    /* The arguments are read: from here on nothing fails until the result is built. */
    self->pending = 0;
    self->has_follower = has_follower;
    if (has_follower)
        memcpy(self->p_follower, p_follower, sizeof p_follower);

    update_reference(self, r, v_r, a_r);
    /* Nominal input, eq. (10) with the reference acceleration. */
    double *u_no = self->u_nominal;
    for (int j = 0; j < 3; j++)
        u_no[j] = self->mff * a_r[j] + self->cfg.damping * (v_r[j] - self->v[j]) +
                  self->cfg.stiffness * (r[j] - self->p[j]);
    barrier_rows(self);

    switch (self->cfg.method) {
    case METHOD_IA_ACBF:
    case METHOD_CBF: {
        int finite = isfinite(u_no[0]) && isfinite(u_no[1]) && isfinite(u_no[2]);
        for (Py_ssize_t i = 0; i < self->n && finite; i++)
            finite = isfinite(self->bd[i].b);
        if (finite)
            return settle(self, u_no, gather_boundary_rows(self, 1), 1, self->path_free, 0, 0.0);
        /* the braking fallback: the caller's, with every boundary's row */
        return leave_pending(self, u_no, 0, gather_boundary_rows(self, 0), 1, self->path_free,
                             0, 0.0, 0, 0);
    }
    case METHOD_APF: {
        double force[3];
        repulsion(self, force);
        for (int j = 0; j < 3; j++)
            u_safe[j] = u_no[j] + force[j];
        return settle(self, u_safe, 0, 0, self->path_free, 0, 0.0);
    }
    case METHOD_EXTERNAL: /* the safe input is the caller's, then the physical rows' */
        return leave_pending(self, u_no, 0, gather_boundary_rows(self, 1), 0, self->path_method,
                             0, 0.0, 0, 1);
    default: /* none */
        return settle(self, u_no, 0, 0, self->path_free, 0, 0.0);
    }
}

PyDoc_STRVAR(pending_doc,
"pending()\n"
"--\n\n"
"The tick waiting for finish(): (target, A, b), the input to project [N] and the rows\n"
"A u >= b in force (the adaptive, then the physical); while awaiting_method, u_no and the\n"
"adaptive rows in force; for the braking fallback, every boundary's row.");

static PyObject *
Kernel_pending(KernelObject *self, PyObject *Py_UNUSED(ignored))
{
    if (!self->pending) {
        PyErr_SetString(PyExc_RuntimeError, "no tick is waiting for finish()");
        return NULL;
    }
    const Py_ssize_t m = self->n_rows;
    PyObject *out = PyTuple_New(3), *item, *b;
    if (out == NULL)
        return NULL;
    if ((item = floats_of(self->target, 3, 0)) == NULL)
        goto error;
    PyTuple_SET_ITEM(out, 0, item);
    if ((item = PyTuple_New(m)) == NULL)
        goto error;
    PyTuple_SET_ITEM(out, 1, item); /* A, filled below */
    if ((b = PyTuple_New(m)) == NULL)
        goto error;
    PyTuple_SET_ITEM(out, 2, b);
    for (Py_ssize_t i = 0; i < m; i++) {
        PyObject *row = floats_of(self->rows[i].a, 3, 0);
        if (row == NULL)
            goto error;
        PyTuple_SET_ITEM(item, i, row);
        PyObject *bi = PyFloat_FromDouble(self->rows[i].b);
        if (bi == NULL)
            goto error;
        PyTuple_SET_ITEM(b, i, bi);
    }
    return out;
error:
    Py_DECREF(out);
    return NULL;
}

PyDoc_STRVAR(finish_doc,
"finish(ux, uy, uz, solve_path, qp_ok)\n"
"--\n\n"
"Complete the pending tick with the input u [N] found in Python: its method's (then\n"
"projected on the physical rows), or the projection pending() asked for; then integration\n"
"(eq. 9), Events 1-4 (eqs. 14-17), confidence and Delta h (eqs. 18-21). Returns the result\n"
"tuple, or None when the physical rows need the caller's solver again (pending()).");

static PyObject *
Kernel_finish(KernelObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double u[3];
    if (nargs != 5) {
        PyErr_Format(PyExc_TypeError, "finish takes 5 arguments, got %zd", nargs);
        return NULL;
    }
    if (!self->pending) {
        PyErr_SetString(PyExc_RuntimeError, "no tick is waiting for finish()");
        return NULL;
    }
    for (int j = 0; j < 3; j++) {
        u[j] = PyFloat_AsDouble(args[j]);
        if (u[j] == -1.0 && PyErr_Occurred())
            return NULL;
    }
    if (!PyUnicode_Check(args[3])) {
        PyErr_Format(PyExc_TypeError, "solve_path must be a str, got %R", args[3]);
        return NULL;
    }
    int qp_ok = PyObject_IsTrue(args[4]);
    if (qp_ok < 0)
        return NULL;
    if (!self->pending) { /* a conversion above ran Python code that moved the kernel on */
        PyErr_SetString(PyExc_RuntimeError, "no tick is waiting for finish()");
        return NULL;
    }
    self->pending = 0;
    if (self->pending_method && qp_ok) /* the method's input, then the physical rows */
        return settle(self, u, 0, 0, args[3], 0, 0.0);
    const int physical = self->pending_physical;
    if (!physical || !qp_ok) /* the yaw stopped by phys_tick stays stopped */
        return finish_tick(self, u, args[3], qp_ok, physical ? self->n_in_force : 0,
                           physical && self->yaw_blocked);
    const double size = norm3(u);
    double u_bound = self->u_bound;
    if (size > u_bound) { /* rows may join: project again */
        u_bound = size * U_GROWTH;
        phys_grow(self, u_bound);
    }
    else if (size > self->reach_bound && has_reach(self, self->n_in_force))
        phys_bound_reach(self, size * U_GROWTH);
    else /* NaN too */
        return finish_tick(self, u, args[3], 1, self->n_in_force, self->yaw_blocked);
    double target[3];
    memcpy(target, self->target, sizeof target);
    PyObject *free_path = Py_NewRef(self->free_path);
    PyObject *out = settle(self, target, self->n_base, self->pending_box, free_path, 1, u_bound);
    Py_DECREF(free_path);
    return out;
}

static PyObject *
Kernel_get_position(KernelObject *self, void *Py_UNUSED(closure))
{
    return floats_of(self->p, 3, 0);
}

static PyObject *
Kernel_get_velocity(KernelObject *self, void *Py_UNUSED(closure))
{
    return floats_of(self->v, 3, 0);
}

static PyObject *
Kernel_get_n(KernelObject *self, void *Py_UNUSED(closure))
{
    return PyLong_FromSsize_t(self->n);
}

static PyObject *
Kernel_get_dt(KernelObject *self, void *Py_UNUSED(closure))
{
    return PyFloat_FromDouble(self->dt);
}

static PyObject *
Kernel_get_centers(KernelObject *self, void *Py_UNUSED(closure))
{
    PyObject *out = PyTuple_New(self->n);
    if (out == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < self->n; i++) {
        PyObject *row = floats_of(self->bd[i].c, 3, 0);
        if (row == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyTuple_SET_ITEM(out, i, row);
    }
    return out;
}

static PyObject *
Kernel_get_object_centers(KernelObject *self, void *Py_UNUSED(closure))
{
    PyObject *out = PyTuple_New(self->sc.m);
    if (out == NULL)
        return NULL;
    for (Py_ssize_t j = 0; j < self->sc.m; j++) {
        PyObject *row = floats_of(self->sc.centers[j], 3, 0);
        if (row == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyTuple_SET_ITEM(out, j, row);
    }
    return out;
}

/* PyKernel.awaiting_method: the pending tick waits for the caller's method's input. */
static PyObject *
Kernel_get_awaiting_method(KernelObject *self, void *Py_UNUSED(closure))
{
    return PyBool_FromLong(self->pending && self->pending_method);
}

static PyObject *
Kernel_get_enabled(KernelObject *self, void *Py_UNUSED(closure))
{
    return BOUNDARY_FLAGS(self, enabled);
}

static PyObject *
Kernel_get_r0(KernelObject *self, void *Py_UNUSED(closure))
{
    return BOUNDARY_DOUBLES(self, r0);
}

static PyObject *
Kernel_get_margins(KernelObject *self, void *Py_UNUSED(closure))
{
    return BOUNDARY_DOUBLES(self, margin);
}

/* PyKernel.radii: r0 + margin - Delta h of every boundary, as the next tick will use it. */
static PyObject *
Kernel_get_radii(KernelObject *self, void *Py_UNUSED(closure))
{
    PyObject *out = PyTuple_New(self->n);
    if (out == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < self->n; i++) {
        const BoundaryState *bd = &self->bd[i];
        PyObject *item = PyFloat_FromDouble(bd->r0 + bd->margin - bd->delta_h);
        if (item == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyTuple_SET_ITEM(out, i, item);
    }
    return out;
}

static PyMethodDef Kernel_methods[] = {
    {"configure", (PyCFunction)(void (*)(void))Kernel_configure, METH_VARARGS | METH_KEYWORDS,
     configure_doc},
    {"set_params", (PyCFunction)(void (*)(void))Kernel_set_params, METH_FASTCALL,
     set_params_doc},
    {"set_centers", (PyCFunction)(void (*)(void))Kernel_set_centers, METH_FASTCALL,
     set_centers_doc},
    {"set_enabled", (PyCFunction)Kernel_set_enabled, METH_O, set_enabled_doc},
    {"set_r0", (PyCFunction)Kernel_set_r0, METH_O, set_r0_doc},
    {"set_margins", (PyCFunction)Kernel_set_margins, METH_O, set_margins_doc},
    {"set_state", (PyCFunction)(void (*)(void))Kernel_set_state, METH_FASTCALL, set_state_doc},
    {"set_collision", (PyCFunction)(void (*)(void))Kernel_set_collision, METH_FASTCALL,
     set_collision_doc},
    {"set_objects", (PyCFunction)Kernel_set_objects, METH_O, set_objects_doc},
    {"set_object_centers", (PyCFunction)(void (*)(void))Kernel_set_object_centers,
     METH_FASTCALL, set_object_centers_doc},
    {"set_object_enabled", (PyCFunction)Kernel_set_object_enabled, METH_O,
     set_object_enabled_doc},
    {"set_limits", (PyCFunction)(void (*)(void))Kernel_set_limits, METH_FASTCALL,
     set_limits_doc},
    {"set_hand", (PyCFunction)(void (*)(void))Kernel_set_hand, METH_FASTCALL, set_hand_doc},
    {"reset", (PyCFunction)Kernel_reset, METH_O, reset_doc},
    {"intention", (PyCFunction)Kernel_intention, METH_NOARGS, intention_doc},
    {"set_intention", (PyCFunction)(void (*)(void))Kernel_set_intention, METH_FASTCALL,
     set_intention_doc},
    {"step", (PyCFunction)(void (*)(void))Kernel_step, METH_FASTCALL, step_doc},
    {"pending", (PyCFunction)Kernel_pending, METH_NOARGS, pending_doc},
    {"finish", (PyCFunction)(void (*)(void))Kernel_finish, METH_FASTCALL, finish_doc},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef Kernel_getset[] = {
    {"position", (getter)Kernel_get_position, NULL, "(x, y, z) proxy position [m]", NULL},
    {"velocity", (getter)Kernel_get_velocity, NULL, "(x, y, z) proxy velocity [m/s]", NULL},
    {"n", (getter)Kernel_get_n, NULL, "number of boundaries", NULL},
    {"dt", (getter)Kernel_get_dt, NULL, "tick [s]", NULL},
    {"centers", (getter)Kernel_get_centers, NULL, "n boundary centres (x, y, z) [m]", NULL},
    {"object_centers", (getter)Kernel_get_object_centers, NULL,
     "the objects' centres (x, y, z) [m]", NULL},
    {"awaiting_method", (getter)Kernel_get_awaiting_method, NULL,
     "the pending tick waits for the caller's method's input (external)", NULL},
    {"enabled", (getter)Kernel_get_enabled, NULL, "n flags: the boundary constrains the proxy",
     NULL},
    {"r0", (getter)Kernel_get_r0, NULL, "n initial radii [m]", NULL},
    {"margins", (getter)Kernel_get_margins, NULL, "n radius growths [m]", NULL},
    {"radii", (getter)Kernel_get_radii, NULL, "n current radii r0 + margin - Delta h [m]", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

PyDoc_STRVAR(Kernel_doc,
"Kernel(r0, dt)\n"
"--\n\n"
"The per-tick state and arithmetic of a SafetyLayer with len(r0) boundaries of initial\n"
"radii r0 [m] and the tick dt [s]: centres at the origin and at rest, all enabled, no\n"
"margins, not configured yet. sandbox.safety.kernel.PyKernel is the reference.");

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "sandbox.safety._kernel.Kernel",
    .tp_basicsize = sizeof(KernelObject),
    .tp_itemsize = 0,
    .tp_dealloc = (destructor)Kernel_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = Kernel_doc,
    .tp_methods = Kernel_methods,
    .tp_getset = Kernel_getset,
    .tp_new = Kernel_new,
};

static struct PyModuleDef kernel_module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "sandbox.safety._kernel",
    .m_doc = "The safety layer's per-tick state and arithmetic in C (kernel.py is the reference).",
    .m_size = -1,
};

PyMODINIT_FUNC
PyInit__kernel(void)
{
    if (PyType_Ready(&KernelType) < 0)
        return NULL;
    PyObject *module = PyModule_Create(&kernel_module);
    if (module == NULL)
        return NULL;
    PyObject *result_fields = PyTuple_New(N_RESULT);
    PyObject *config_fields = PyTuple_New(N_CONFIG);
    PyObject *methods = PyTuple_New(N_METHODS);
    int failed = result_fields == NULL || config_fields == NULL || methods == NULL;
    for (Py_ssize_t i = 0; i < N_METHODS && !failed; i++) {
        PyObject *name = PyUnicode_InternFromString(METHOD_NAMES[i]);
        failed = name == NULL;
        if (!failed)
            PyTuple_SET_ITEM(methods, i, name);
    }
    for (Py_ssize_t i = 0; i < N_RESULT && !failed; i++) {
        PyObject *name = PyUnicode_InternFromString(RESULT_NAMES[i]);
        failed = name == NULL;
        if (!failed)
            PyTuple_SET_ITEM(result_fields, i, name);
    }
    for (Py_ssize_t i = 0; i < N_CONFIG && !failed; i++) {
        PyObject *name = PyUnicode_InternFromString(CONFIG[i].name);
        failed = name == NULL;
        if (!failed)
            PyTuple_SET_ITEM(config_fields, i, name);
    }
    if (failed || PyModule_AddObjectRef(module, "Kernel", (PyObject *)&KernelType) < 0 ||
        PyModule_AddObjectRef(module, "RESULT_FIELDS", result_fields) < 0 ||
        PyModule_AddObjectRef(module, "CONFIG_FIELDS", config_fields) < 0 ||
        PyModule_AddObjectRef(module, "METHODS", methods) < 0) {
        Py_XDECREF(result_fields);
        Py_XDECREF(config_fields);
        Py_XDECREF(methods);
        Py_DECREF(module);
        return NULL;
    }
    Py_DECREF(result_fields);
    Py_DECREF(config_fields);
    Py_DECREF(methods);
    return module;
}
