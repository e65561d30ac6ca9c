/*
 * sandbox.safety._kernel: the per-tick arithmetic of SafetyLayer.step in C.
 *
 * The pure-Python code is the reference and the fallback when this module is not built:
 * SafetyLayer._update_reference and SafetyLayer.step (layer.py), barrier_rows (barrier.py),
 * the free check and project_few of SafetyQP.solve (qp.py), detect and IntentionState.update
 * (intention.py) and repulsion (apf.py). Each function here is a transcription of one of
 * them on plain doubles, with the same variable names and the same order of operations, so
 * that both paths give the same floats (tests/test_kernel.py compares them on every tick).
 * Only what needs a general solver stays in Python: OSQP and the braking fallback.
 *
 * One tick, from Python:
 *
 *     raw = kernel.step(p_reference, p_follower)   # p_follower: 3 numbers or None
 *     if raw is None:                              # u_no unsafe and no closed form
 *         u_nominal, A, b = kernel.pending()       # solve with OSQP, or brake
 *         raw = kernel.finish(ux, uy, uz, solve_path, qp_ok)
 *
 * raw is one tuple: (u_nominal, u_safe, position, velocity, h_tilde, confidence, delta_h,
 * interaction, e1, e2, e3, e4, rho, qp_ok, solve_path), the 3-vectors and the per-boundary
 * values as tuples of floats (bools for interaction and e2), which StepResult reads lazily.
 *
 * The state (the proxy, the reference filter, the intention state of every boundary) lives
 * in the Kernel object; the methods set_* / reset / configure / set_intention write it and
 * the getters read it. A Kernel holds no Python object but two interned strings, and the
 * module has no mutable global state beyond the type object.
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "../_floats.h"

#define APF_MIN_DISTANCE 1e-3  /* apf._MIN_DISTANCE [m] */
#define FEASIBILITY_TOL 1e-9   /* qp._FEASIBILITY_TOL [m/s^2] */
#define N_RESULT 15            /* items of the tuple a tick returns */

enum { METHOD_IA_ACBF, METHOD_CBF, METHOD_APF, METHOD_NONE };
enum { PATH_FREE, PATH_CLOSED_FORM, PATH_SOLVER };  /* PATH_SOLVER: Python takes over */

/* One spherical boundary: its geometry, its parameters and state, and this tick's values. */
typedef struct {
    double c[3], c_dot[3], c_ddot[3]; /* centre [m], its velocity and acceleration */
    double r0;                        /* initial radius [m] */
    int enabled;                      /* its row constrains the proxy */
    /* eqs. (18)-(21): r, D, k, c1, c2 and the saturations of Delta h */
    double growth_rate, decay_rate, learning_gain, c1, c2, delta_h_min, delta_h_max;
    /* IntentionState: phase, confidence at the phase switch, time in phase, c_t, Delta h */
    int growing;
    double c0, t, confidence, delta_h;
    /* this tick */
    double delta_h_start; /* Delta h at the start of the tick [m] */
    double radius;     /* r0 - Delta h at the start of the tick [m] */
    double a[3], b;    /* barrier row a . u >= b */
    double h_tilde;    /* h~ at the current state [m] */
    double normal[3];  /* n_c, centre to proxy after a coasting step */
    double h_new;      /* h~ at the new position, with the new Delta h [m] */
    int e2, interaction;
} BoundaryState;

/* A row in force (enabled), gathered for the QP. */
typedef struct {
    double a[3], b, slack;
} Row;

typedef struct {
    PyObject_HEAD
    Py_ssize_t n;       /* boundaries, fixed at construction */
    BoundaryState *bd;  /* n */
    Row *rows;          /* n, scratch of the QP */
    int configured;
    /* SafetyConfig */
    double dt, proxy_mass, barrier_mass, stiffness, damping, mff, alpha1, alpha2, filter_gain;
    int method, has_u_max, fast_path;
    double u_max, p_ref, h_ref, u_ref1, u_ref2, apf_gain, apf_influence;
    /* the proxy */
    double p[3], v[3];
    /* the reference filter: last sample, filtered velocity and acceleration */
    int has_p_ref_prev;
    double p_ref_prev[3], v_ref[3], a_ref[3];
    /* the tick in progress; pending: step() returned None and waits for finish() */
    int pending;
    double u_nominal[3];
    int has_follower;
    double p_follower[3];
    PyObject *path_free, *path_closed_form; /* interned "free", "closed-form" */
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

#define BOUNDARY_DOUBLES(k, field) boundary_doubles((k), offsetof(BoundaryState, field))
#define BOUNDARY_FLAGS(k, field) boundary_flags((k), offsetof(BoundaryState, field))

/* -- the tick ---------------------------------------------------------------------------- */

/* SafetyLayer._update_reference: filtered finite-difference reference velocity v_r and
 * acceleration a_r (SPEC section 2). The first sample has no difference: both stay. */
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
    const double dt = k->dt, alpha1 = k->alpha1;
    const double lam = 1.0 - k->alpha2 * dt;
    const double k_psi = 1.0 / ((1.0 + alpha1 * dt) * dt);
    const double inv_dt = 1.0 / dt, inv_dt2 = 1.0 / (dt * dt), inv_m = 1.0 / k->barrier_mass;
    for (Py_ssize_t i = 0; i < k->n; i++) {
        BoundaryState *bd = &k->bd[i];
        bd->delta_h_start = bd->delta_h;
        const double radius = bd->radius = bd->r0 - bd->delta_h;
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

/* The box |u_j| <= u_max of SafetyQP, as `max(map(abs, u)) <= u_max` (NaN: outside). */
static int
in_box(const KernelObject *k, const double u[3])
{
    if (!k->has_u_max)
        return 1;
    double biggest = fabs(u[0]);
    for (int j = 1; j < 3; j++) {
        if (fabs(u[j]) > biggest)
            biggest = fabs(u[j]);
    }
    return biggest <= k->u_max;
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

/* SafetyQP.solve up to OSQP, eq. (5): PATH_FREE (u_no is safe) or PATH_CLOSED_FORM with u
 * set, or PATH_SOLVER when OSQP must decide. Only the enabled rows are in force. */
static int
solve_without_osqp(KernelObject *k, double u[3])
{
    Py_ssize_t m = 0;
    for (Py_ssize_t i = 0; i < k->n; i++) {
        const BoundaryState *bd = &k->bd[i];
        if (!bd->enabled)
            continue;
        memcpy(k->rows[m].a, bd->a, sizeof bd->a);
        k->rows[m].b = bd->b;
        m++;
    }
    const double *u_no = k->u_nominal;
    if (in_box(k, u_no) && feasible(u_no, k->rows, m, 0.0)) {
        memcpy(u, u_no, 3 * sizeof(double));
        return PATH_FREE;
    }
    if (k->fast_path && m > 0 && project_few(u_no, k->rows, m, u) && in_box(k, u))
        return PATH_CLOSED_FORM;
    return PATH_SOLVER;
}

/* apf.repulsion over the enabled boundaries: Khatib's F_i = eta (1/rho_i - 1/rho0) / rho_i^2 n_i
 * within the influence distance rho0, rho_i = h~_i clamped to 1 mm. */
static void
repulsion(const KernelObject *k, double force[3])
{
    force[0] = force[1] = force[2] = 0.0;
    for (Py_ssize_t i = 0; i < k->n; i++) {
        const BoundaryState *bd = &k->bd[i];
        if (!bd->enabled || !(bd->h_tilde <= k->apf_influence))
            continue;
        const double rho = APF_MIN_DISTANCE > bd->h_tilde ? APF_MIN_DISTANCE : bd->h_tilde;
        const double magnitude =
            k->apf_gain * (1.0 / rho - 1.0 / k->apf_influence) / (rho * rho);
        for (int j = 0; j < 3; j++)
            force[j] = force[j] + magnitude * bd->normal[j];
    }
}

/* IntentionState.update for boundary bd: phases, confidence (eqs. 18-19) and, if adapt, the
 * adaptation of Delta h (eqs. 20-21). */
static void
update_intention(BoundaryState *bd, double dt, int adapt)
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
        c = bd->confidence = bd->c0 * exp(-bd->decay_rate * t); /* (19) */
    if (!adapt)
        return;
    double value;
    if (c >= bd->c2) /* (20) */
        value = bd->delta_h + bd->learning_gain;
    else if (c <= bd->c1)
        value = bd->delta_h - bd->learning_gain;
    else
        return;
    value = bd->delta_h_min > value ? bd->delta_h_min : value; /* (21) */
    bd->delta_h = bd->delta_h_max < value ? bd->delta_h_max : value;
}

/* The rest of SafetyLayer.step once the safe input u_safe is known: integration (eq. 9),
 * Events 1-4 at the new state (eqs. 14-17), confidence and Delta h (18-21), the outputs. */
static PyObject *
finish_tick(KernelObject *k, const double u_safe[3], PyObject *solve_path, int qp_ok)
{
    const double dt = k->dt, s = dt / k->proxy_mass;
    const double *u_no = k->u_nominal;
    k->pending = 0;

    /* Semi-implicit Euler, eq. (9). */
    for (int j = 0; j < 3; j++) {
        k->v[j] = k->v[j] + s * u_safe[j];
        k->p[j] = k->p[j] + dt * k->v[j];
    }
    const double *p = k->p;

    /* h~ at the new position, with this tick's radii. */
    for (Py_ssize_t i = 0; i < k->n; i++) {
        BoundaryState *bd = &k->bd[i];
        const double dx = p[0] - bd->c[0], dy = p[1] - bd->c[1], dz = p[2] - bd->c[2];
        bd->h_new = sqrt(dx * dx + dy * dy + dz * dz) - bd->radius;
    }

    /* intention.detect: E1 (14), E3 (16), E4 (17) with rho = u_p . u_no / ||u_no||^2. */
    int e1 = 1;
    if (k->has_follower) {
        const double gx = p[0] - k->p_follower[0], gy = p[1] - k->p_follower[1],
                     gz = p[2] - k->p_follower[2];
        e1 = gx * gx + gy * gy + gz * gz <= k->p_ref * k->p_ref;
    }
    const double norm2 = u_no[0] * u_no[0] + u_no[1] * u_no[1] + u_no[2] * u_no[2];
    const double rho =
        norm2 > 0.0 ? (u_safe[0] * u_no[0] + u_safe[1] * u_no[1] + u_safe[2] * u_no[2]) / norm2
                    : 1.0;
    const int e3 = norm2 >= k->u_ref1 * k->u_ref1;
    const int e4 = rho <= k->u_ref2;

    /* E2 (15) and the transient intention per boundary; a disabled boundary is never
     * interacted with. Then the quantification and adaptation. */
    const int adapt = k->method == METHOD_IA_ACBF;
    int changed = 0;
    for (Py_ssize_t i = 0; i < k->n; i++) {
        BoundaryState *bd = &k->bd[i];
        bd->e2 = bd->h_new <= k->h_ref;
        bd->interaction = e1 && e3 && e4 && bd->e2 && bd->enabled;
        update_intention(bd, dt, adapt);
        changed |= bd->delta_h != bd->delta_h_start;
    }
    if (changed) { /* report h~ with the boundary as it now is */
        for (Py_ssize_t i = 0; i < k->n; i++) {
            BoundaryState *bd = &k->bd[i];
            bd->h_new = bd->h_new + bd->delta_h - bd->delta_h_start;
        }
    }

    /* The result tuple, in StepResult's order. */
    PyObject *result = PyTuple_New(N_RESULT), *item;
    if (result == NULL)
        return NULL;
    Py_ssize_t at = 0;
#define PUT(expr)                                                                          \
    do {                                                                                   \
        if ((item = (expr)) == NULL) {                                                     \
            Py_DECREF(result); /* the items not set yet are NULL: fine for the dealloc */ \
            return NULL;                                                                   \
        }                                                                                  \
        PyTuple_SET_ITEM(result, at++, item);                                              \
    } while (0)
    PUT(floats_of(u_no, 3, 0));              /* u_nominal */
    PUT(floats_of(u_safe, 3, 0));            /* u_safe */
    PUT(floats_of(k->p, 3, 0));              /* position */
    PUT(floats_of(k->v, 3, 0));              /* velocity */
    PUT(BOUNDARY_DOUBLES(k, h_new));         /* h_tilde */
    PUT(BOUNDARY_DOUBLES(k, confidence));    /* confidence */
    PUT(BOUNDARY_DOUBLES(k, delta_h));       /* delta_h */
    PUT(BOUNDARY_FLAGS(k, interaction));     /* interaction */
    PUT(PyBool_FromLong(e1));                /* events: e1, e2, e3, e4, rho */
    PUT(BOUNDARY_FLAGS(k, e2));
    PUT(PyBool_FromLong(e3));
    PUT(PyBool_FromLong(e4));
    PUT(PyFloat_FromDouble(rho));
    PUT(PyBool_FromLong(qp_ok));             /* qp_ok */
    PUT(Py_NewRef(solve_path));              /* solve_path */
#undef PUT
    return result;
}

/* -- the Kernel type --------------------------------------------------------------------- */

static PyObject *
Kernel_new(PyTypeObject *type, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"radii", NULL};
    PyObject *radii_obj;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "O:Kernel", kwlist, &radii_obj))
        return NULL;
    Py_ssize_t n = PySequence_Length(radii_obj);
    if (n < 0)
        return NULL;
    double *radii = PyMem_Calloc(n > 0 ? n : 1, sizeof(double));
    if (radii == NULL)
        return PyErr_NoMemory();
    if (read_doubles(radii_obj, n, radii, "radii") < 0) {
        PyMem_Free(radii);
        return NULL;
    }
    KernelObject *self = (KernelObject *)type->tp_alloc(type, 0); /* zeroed */
    if (self == NULL) {
        PyMem_Free(radii);
        return NULL;
    }
    self->n = n;
    self->bd = PyMem_Calloc(n > 0 ? n : 1, sizeof(BoundaryState));
    self->rows = PyMem_Calloc(n > 0 ? n : 1, sizeof(Row));
    self->path_free = PyUnicode_InternFromString("free");
    self->path_closed_form = PyUnicode_InternFromString("closed-form");
    if (self->bd == NULL || self->rows == NULL || self->path_free == NULL ||
        self->path_closed_form == NULL) {
        PyMem_Free(radii);
        Py_DECREF(self); /* Kernel_dealloc frees what was allocated */
        return PyErr_Occurred() ? NULL : PyErr_NoMemory();
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        self->bd[i].r0 = radii[i];
        self->bd[i].radius = radii[i];
        self->bd[i].enabled = 1;
    }
    PyMem_Free(radii);
    return (PyObject *)self;
}

static void
Kernel_dealloc(KernelObject *self)
{
    PyMem_Free(self->bd);
    PyMem_Free(self->rows);
    Py_XDECREF(self->path_free);
    Py_XDECREF(self->path_closed_form);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

PyDoc_STRVAR(configure_doc,
"configure(*, dt, proxy_mass, barrier_mass, stiffness, damping, reference_acceleration,\n"
"          alpha1, alpha2,"
"          filter_gain, method, u_max, fast_path, p_ref, h_ref, u_ref1, u_ref2, apf_gain,\n"
"          apf_influence)\n"
"--\n\n"
"Set the scalars of SafetyConfig (and the tick dt and the reference filter's gain).\n"
"u_max: None for no box. Must be called before the first step.");

static PyObject *
Kernel_configure(KernelObject *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {
        "dt", "proxy_mass", "barrier_mass", "stiffness", "damping", "reference_acceleration",
        "alpha1",
        "alpha2", "filter_gain", "method", "u_max", "fast_path", "p_ref", "h_ref", "u_ref1",
        "u_ref2", "apf_gain", "apf_influence", NULL,
    };
    double dt, mass, barrier_mass, stiffness, damping, alpha1, alpha2, filter_gain;
    double p_ref, h_ref, u_ref1, u_ref2, apf_gain, apf_influence, u_max = 0.0;
    int reference_acceleration, fast_path, method;
    const char *method_name;
    PyObject *u_max_obj;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "dddddpdddsOpdddddd:configure", kwlist,
                                     &dt, &mass, &barrier_mass, &stiffness, &damping, &reference_acceleration,
                                     &alpha1, &alpha2, &filter_gain, &method_name, &u_max_obj,
                                     &fast_path, &p_ref, &h_ref, &u_ref1, &u_ref2, &apf_gain,
                                     &apf_influence))
        return NULL;
    if (strcmp(method_name, "ia-acbf") == 0)
        method = METHOD_IA_ACBF;
    else if (strcmp(method_name, "cbf") == 0)
        method = METHOD_CBF;
    else if (strcmp(method_name, "apf") == 0)
        method = METHOD_APF;
    else if (strcmp(method_name, "none") == 0)
        method = METHOD_NONE;
    else {
        PyErr_Format(PyExc_ValueError, "method must be one of ia-acbf, cbf, apf, none, got '%s'",
                     method_name);
        return NULL;
    }
    if (u_max_obj != Py_None) {
        u_max = PyFloat_AsDouble(u_max_obj);
        if (u_max == -1.0 && PyErr_Occurred())
            return NULL;
    }
    if (!(isfinite(dt) && dt > 0.0 && isfinite(mass) && mass > 0.0 && isfinite(barrier_mass) &&
          barrier_mass > 0.0)) {
        PyErr_SetString(PyExc_ValueError,
                        "dt, proxy_mass and barrier_mass must be positive numbers");
        return NULL;
    }
    self->dt = dt;
    self->proxy_mass = mass;
    self->barrier_mass = barrier_mass; /* the mass the barrier rows assume */
    self->stiffness = stiffness;
    self->damping = damping;
    self->mff = reference_acceleration ? mass : 0.0; /* the M_p a_r feed-forward of eq. (10) */
    self->alpha1 = alpha1;
    self->alpha2 = alpha2;
    self->filter_gain = filter_gain;
    self->method = method;
    self->has_u_max = u_max_obj != Py_None;
    self->u_max = u_max;
    self->fast_path = fast_path;
    self->p_ref = p_ref;
    self->h_ref = h_ref;
    self->u_ref1 = u_ref1;
    self->u_ref2 = u_ref2;
    self->apf_gain = apf_gain;
    self->apf_influence = apf_influence;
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

PyDoc_STRVAR(reset_doc,
"reset(position)\n"
"--\n\n"
"Put the proxy at rest at position [m] and forget the reference history.");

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
"One tick of SafetyLayer.step: the reference filter, the nominal input (eq. 10), the barrier\n"
"rows, and the safe input by method (ia-acbf / cbf: free check and closed-form projection;\n"
"apf: repulsion; none: u_no), then finish().\n\n"
"Returns the tick's result tuple, or None when the filter needs OSQP or the braking fallback\n"
"(u_no unsafe and no closed form, or non-finite inputs): read pending() and call finish().");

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
    /* Nominal input, eq. (10) with the reference acceleration (SPEC section 2). */
    double *u_no = self->u_nominal;
    for (int j = 0; j < 3; j++)
        u_no[j] = self->mff * a_r[j] + self->damping * (v_r[j] - self->v[j]) +
                  self->stiffness * (r[j] - self->p[j]);
    barrier_rows(self);

    switch (self->method) {
    case METHOD_IA_ACBF:
    case METHOD_CBF: {
        int finite = isfinite(u_no[0]) && isfinite(u_no[1]) && isfinite(u_no[2]);
        for (Py_ssize_t i = 0; i < self->n && finite; i++)
            finite = isfinite(self->bd[i].b);
        int path = finite ? solve_without_osqp(self, u_safe) : PATH_SOLVER;
        if (path == PATH_SOLVER) { /* OSQP or the braking fallback: SafetyLayer._filter */
            self->pending = 1;
            Py_RETURN_NONE;
        }
        return finish_tick(self, u_safe,
                           path == PATH_FREE ? self->path_free : self->path_closed_form, 1);
    }
    case METHOD_APF: {
        double force[3];
        repulsion(self, force);
        for (int j = 0; j < 3; j++)
            u_safe[j] = u_no[j] + force[j];
        return finish_tick(self, u_safe, self->path_free, 1);
    }
    default: /* none */
        return finish_tick(self, u_no, self->path_free, 1);
    }
}

PyDoc_STRVAR(pending_doc,
"pending()\n"
"--\n\n"
"The tick waiting for finish(): (u_nominal, A, b), the nominal input and the barrier rows\n"
"A u >= b of every boundary (enabled or not).");

static PyObject *
Kernel_pending(KernelObject *self, PyObject *Py_UNUSED(ignored))
{
    if (!self->pending) {
        PyErr_SetString(PyExc_RuntimeError, "no tick is waiting for finish()");
        return NULL;
    }
    PyObject *out = PyTuple_New(3), *item;
    if (out == NULL)
        return NULL;
    if ((item = floats_of(self->u_nominal, 3, 0)) == NULL)
        goto error;
    PyTuple_SET_ITEM(out, 0, item);
    if ((item = PyTuple_New(self->n)) == NULL)
        goto error;
    PyTuple_SET_ITEM(out, 1, item); /* A, filled below */
    for (Py_ssize_t i = 0; i < self->n; i++) {
        PyObject *row = floats_of(self->bd[i].a, 3, 0);
        if (row == NULL)
            goto error;
        PyTuple_SET_ITEM(item, i, row);
    }
    if ((item = BOUNDARY_DOUBLES(self, b)) == NULL)
        goto error;
    PyTuple_SET_ITEM(out, 2, item);
    return out;
error:
    Py_DECREF(out);
    return NULL;
}

PyDoc_STRVAR(finish_doc,
"finish(ux, uy, uz, solve_path, qp_ok)\n"
"--\n\n"
"Complete the pending tick with the safe input u found in Python: integration (eq. 9),\n"
"Events 1-4 (eqs. 14-17), confidence and Delta h (eqs. 18-21). Returns the result tuple.");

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
    return finish_tick(self, u, args[3], qp_ok);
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

static PyMethodDef Kernel_methods[] = {
    {"configure", (PyCFunction)(void (*)(void))Kernel_configure, METH_VARARGS | METH_KEYWORDS,
     configure_doc},
    {"set_params", (PyCFunction)(void (*)(void))Kernel_set_params, METH_FASTCALL,
     set_params_doc},
    {"set_centers", (PyCFunction)(void (*)(void))Kernel_set_centers, METH_FASTCALL,
     set_centers_doc},
    {"set_enabled", (PyCFunction)Kernel_set_enabled, METH_O, set_enabled_doc},
    {"set_state", (PyCFunction)(void (*)(void))Kernel_set_state, METH_FASTCALL, set_state_doc},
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
    {NULL, NULL, NULL, NULL, NULL},
};

PyDoc_STRVAR(Kernel_doc,
"Kernel(radii)\n"
"--\n\n"
"The per-tick state and arithmetic of a SafetyLayer with len(radii) boundaries of initial\n"
"radii r0 [m]: centres at the origin and at rest, all enabled, not configured yet.");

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
    .m_doc = "The per-tick arithmetic of SafetyLayer.step in C (layer.py is the reference).",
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
    if (PyModule_AddObjectRef(module, "Kernel", (PyObject *)&KernelType) < 0) {
        Py_DECREF(module);
        return NULL;
    }
    return module;
}
