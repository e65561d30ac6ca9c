/*
 * sandbox.follower._kernel: the follower's per-tick arithmetic in C.
 *
 * A transcription of sandbox/follower/kernel.py (the reference, and the fallback when this
 * module is not built): cholesky_solve, py_stable_pd, PyChain and PyDynamics, on plain
 * doubles with the same order of operations, so that both give the same floats
 * (tests/test_follower_kernel.py, tests/test_dynamics.py). The joint PD with the dynamics
 * (Dynamics.stable_pd) runs at every physics step and the chain at every control period; in
 * Python they cost ~200 and ~150 us per call here, in C ~1.5 and ~2.
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <string.h>

#include "../_floats.h"

#define MAX_JOINTS 16
#define MAX_ROWS 16 /* of a system solved by cholesky_solve */

/* x = a^-1 b for a symmetric positive definite a (its lower triangle is read): cholesky_solve. */
static void
cholesky_solve(Py_ssize_t n, double a[][MAX_ROWS], const double *b, double *x)
{
    double chol[MAX_ROWS][MAX_ROWS], y[MAX_ROWS];
    for (Py_ssize_t i = 0; i < n; i++)
        for (Py_ssize_t j = 0; j <= i; j++) {
            double s = a[i][j];
            for (Py_ssize_t k = 0; k < j; k++)
                s -= chol[i][k] * chol[j][k];
            chol[i][j] = i == j ? sqrt(s) : s / chol[j][j];
        }
    for (Py_ssize_t i = 0; i < n; i++) {
        double s = b[i];
        for (Py_ssize_t k = 0; k < i; k++)
            s -= chol[i][k] * y[k];
        y[i] = s / chol[i][i];
    }
    for (Py_ssize_t i = n - 1; i >= 0; i--) {
        double s = y[i];
        for (Py_ssize_t k = i + 1; k < n; k++)
            s -= chol[k][i] * x[k];
        x[i] = s / chol[i][i];
    }
}

/* py_stable_pd's arithmetic: v holds kp, kd, q_target, q, qd_target, qd, bias, limit. */
static void
pd_torques(Py_ssize_t n, double mass[][MAX_JOINTS], double v[8][MAX_JOINTS], double dt,
           double *tau)
{
    double a[MAX_ROWS][MAX_ROWS], pd[MAX_JOINTS], x[MAX_JOINTS];
    const double *kp = v[0], *kd = v[1], *q_target = v[2], *q = v[3];
    const double *qd_target = v[4], *qd = v[5], *bias = v[6], *limit = v[7];
    for (Py_ssize_t i = 0; i < n; i++)
        pd[i] = kp[i] * (q_target[i] - q[i] - dt * qd[i]) + kd[i] * (qd_target[i] - qd[i]);
    for (Py_ssize_t i = 0; i < n; i++) {
        for (Py_ssize_t j = 0; j < n; j++)
            a[i][j] = mass[i][j];
        a[i][i] += dt * kd[i] + dt * dt * kp[i];
    }
    cholesky_solve(n, a, pd, x);
    for (Py_ssize_t i = 0; i < n; i++) {
        double s = bias[i];
        for (Py_ssize_t k = 0; k < n; k++)
            s += mass[i][k] * x[k];
        tau[i] = s > limit[i] ? limit[i] : s < -limit[i] ? -limit[i] : s;
    }
}

PyDoc_STRVAR(stable_pd_doc,
"stable_pd(mass, kp, kd, q_target, q, qd_target, qd, bias, limit, dt)\n"
"--\n\n"
"Joint torques of the step-stable PD, clipped to limit: see\n"
"sandbox.follower.kernel.py_stable_pd, which this transcribes.");

static PyObject *
stable_pd(PyObject *Py_UNUSED(module), PyObject *const *args, Py_ssize_t nargs)
{
    static const char *names[8] = {"kp", "kd", "q_target", "q", "qd_target", "qd", "bias",
                                   "limit"};
    double vec[8][MAX_JOINTS], mass[MAX_JOINTS][MAX_JOINTS];
    if (nargs != 10) {
        PyErr_Format(PyExc_TypeError, "stable_pd takes 10 arguments, got %zd", nargs);
        return NULL;
    }
    Py_ssize_t n = PySequence_Size(args[1]);
    if (n < 0)
        return NULL;
    if (n > MAX_JOINTS) {
        PyErr_Format(PyExc_ValueError, "stable_pd takes at most %d joints, got %zd",
                     MAX_JOINTS, n);
        return NULL;
    }
    double dt = PyFloat_AsDouble(args[9]);
    if (dt == -1.0 && PyErr_Occurred())
        return NULL;
    for (int v = 0; v < 8; v++)
        if (read_leading_doubles(args[v + 1], n, vec[v], names[v]) < 0)
            return NULL;
    PyObject *rows = PySequence_Fast(args[0], "mass");
    if (rows == NULL)
        return NULL;
    if (PySequence_Fast_GET_SIZE(rows) < n) {
        PyErr_Format(PyExc_ValueError, "mass needs at least %zd rows", n);
        Py_DECREF(rows);
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++)
        if (read_leading_doubles(PySequence_Fast_GET_ITEM(rows, i), n, mass[i], "mass row") < 0) {
            Py_DECREF(rows);
            return NULL;
        }
    Py_DECREF(rows);
    double tau[MAX_JOINTS];
    pd_torques(n, mass, vec, dt, tau);
    return floats_of(tau, n, 1);
}

PyDoc_STRVAR(rate_doc,
"rate(q, q_prev, per_second) -> list\n\n"
"(q[i] - q_prev[i]) * per_second for each of q's values: sandbox.follower.kernel.py_rate,\n"
"which this transcribes.");

static PyObject *
rate(PyObject *Py_UNUSED(module), PyObject *const *args, Py_ssize_t nargs)
{
    double q[MAX_JOINTS], q_prev[MAX_JOINTS];
    if (nargs != 3) {
        PyErr_Format(PyExc_TypeError, "rate takes 3 arguments, got %zd", nargs);
        return NULL;
    }
    Py_ssize_t n = PySequence_Size(args[0]);
    if (n < 0)
        return NULL;
    if (n > MAX_JOINTS) {
        PyErr_Format(PyExc_ValueError, "rate takes at most %d values, got %zd", MAX_JOINTS, n);
        return NULL;
    }
    double per_second = PyFloat_AsDouble(args[2]);
    if (per_second == -1.0 && PyErr_Occurred())
        return NULL;
    if (read_leading_doubles(args[0], n, q, "q") < 0
        || read_leading_doubles(args[1], n, q_prev, "q_prev") < 0)
        return NULL;
    for (Py_ssize_t i = 0; i < n; i++)
        q[i] = (q[i] - q_prev[i]) * per_second;
    return floats_of(q, n, 1);
}

/* ---- Chain: PyChain's kinematics ---------------------------------------------------- */

typedef struct {
    PyObject_HEAD
    Py_ssize_t n;
    double r_fixed[MAX_JOINTS][9], t_fixed[MAX_JOINTS][3], axis[MAX_JOINTS][3];
    double tool_r[9], tool_t[3];
} ChainObject;

/* A tick's frames: the tool's position and rotation, every joint's origin and axis. */
typedef struct {
    double position[3], rotation[9], origin[MAX_JOINTS][3], z[MAX_JOINTS][3];
} Frames;

static inline void
mat_mul(const double *a, const double *b, double *out)
{
    double r[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            r[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
    memcpy(out, r, sizeof r);
}

static inline void
mat_vec(const double *a, const double *v, double *out)
{
    double r[3];
    for (int i = 0; i < 3; i++)
        r[i] = a[3 * i] * v[0] + a[3 * i + 1] * v[1] + a[3 * i + 2] * v[2];
    memcpy(out, r, sizeof r);
}

static inline void
cross(const double *a, const double *b, double *out)
{
    double r[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                   a[0] * b[1] - a[1] * b[0]};
    memcpy(out, r, sizeof r);
}

static void
axis_rotation(const double *axis, double angle, double *out)
{
    double x = axis[0], y = axis[1], z = axis[2];
    double c = cos(angle), s = sin(angle);
    double t = 1.0 - c;
    double r[9] = {t * x * x + c, t * x * y - s * z, t * x * z + s * y,
                   t * x * y + s * z, t * y * y + c, t * y * z - s * x,
                   t * x * z - s * y, t * y * z + s * x, t * z * z + c};
    memcpy(out, r, sizeof r);
}

static void
chain_frames(const ChainObject *self, const double *q, Frames *f)
{
    double rotation[9] = {1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0}, t[3], turn[9];
    double position[3] = {0.0, 0.0, 0.0};
    for (Py_ssize_t i = 0; i < self->n; i++) {
        mat_vec(rotation, self->t_fixed[i], t);
        for (int k = 0; k < 3; k++)
            position[k] = position[k] + t[k];
        mat_mul(rotation, self->r_fixed[i], rotation);
        memcpy(f->origin[i], position, sizeof position);
        mat_vec(rotation, self->axis[i], f->z[i]);
        axis_rotation(self->axis[i], q[i], turn);
        mat_mul(rotation, turn, rotation);
    }
    mat_vec(rotation, self->tool_t, t);
    for (int k = 0; k < 3; k++)
        f->position[k] = position[k] + t[k];
    mat_mul(rotation, self->tool_r, f->rotation);
}

/* Row i: linear (0-2) then angular (3-5) part of the geometric Jacobian, n columns. */
static void
chain_jacobian(const ChainObject *self, const Frames *f, double jac[6][MAX_JOINTS])
{
    for (Py_ssize_t i = 0; i < self->n; i++) {
        double r[3], linear[3];
        for (int k = 0; k < 3; k++)
            r[k] = f->position[k] - f->origin[i][k];
        cross(f->z[i], r, linear);
        for (int row = 0; row < 3; row++) {
            jac[row][i] = linear[row];
            jac[row + 3][i] = f->z[i][row];
        }
    }
}

static int
Chain_init(ChainObject *self, PyObject *args, PyObject *kwds)
{
    static char *keywords[] = {"joints", "tool", NULL};
    PyObject *joints, *tool;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OO", keywords, &joints, &tool))
        return -1;
    PyObject *seq = PySequence_Fast(joints, "joints must be a sequence");
    if (seq == NULL)
        return -1;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    if (n > MAX_JOINTS) {
        PyErr_Format(PyExc_ValueError, "a Chain has at most %d joints, got %zd", MAX_JOINTS, n);
        Py_DECREF(seq);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *joint = PySequence_Fast(PySequence_Fast_GET_ITEM(seq, i),
                                          "a joint is (rotation, translation, axis)");
        if (joint == NULL || PySequence_Fast_GET_SIZE(joint) != 3
            || read_leading_doubles(PySequence_Fast_GET_ITEM(joint, 0), 9, self->r_fixed[i],
                            "rotation") < 0
            || read_leading_doubles(PySequence_Fast_GET_ITEM(joint, 1), 3, self->t_fixed[i],
                            "translation") < 0
            || read_leading_doubles(PySequence_Fast_GET_ITEM(joint, 2), 3, self->axis[i], "axis") < 0) {
            if (joint != NULL && !PyErr_Occurred())
                PyErr_SetString(PyExc_ValueError, "a joint is (rotation, translation, axis)");
            Py_XDECREF(joint);
            Py_DECREF(seq);
            return -1;
        }
        Py_DECREF(joint);
    }
    Py_DECREF(seq);
    PyObject *parts = PySequence_Fast(tool, "tool must be (rotation, translation)");
    if (parts == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(parts) != 2
        || read_leading_doubles(PySequence_Fast_GET_ITEM(parts, 0), 9, self->tool_r, "rotation") < 0
        || read_leading_doubles(PySequence_Fast_GET_ITEM(parts, 1), 3, self->tool_t, "translation") < 0) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "tool must be (rotation, translation)");
        Py_DECREF(parts);
        return -1;
    }
    Py_DECREF(parts);
    self->n = n;
    return 0;
}

static int
read_angles(const ChainObject *self, PyObject *obj, double *out, const char *name)
{
    return read_leading_doubles(obj, self->n, out, name);
}

PyDoc_STRVAR(fk_doc, "fk(q)\n--\n\nTool position [m] and rotation (row-major 3x3) at q.");

static PyObject *
Chain_fk(ChainObject *self, PyObject *q_obj)
{
    double q[MAX_JOINTS];
    Frames f;
    if (read_angles(self, q_obj, q, "q") < 0)
        return NULL;
    chain_frames(self, q, &f);
    PyObject *p = floats_of(f.position, 3, 0), *r = p == NULL ? NULL : floats_of(f.rotation, 9, 0);
    if (r == NULL) {
        Py_XDECREF(p);
        return NULL;
    }
    return Py_BuildValue("(NN)", p, r);
}

PyDoc_STRVAR(jacobian_doc, "jacobian(q)\n--\n\nGeometric Jacobian of the tool point, 6 rows of n.");

static PyObject *
Chain_jacobian(ChainObject *self, PyObject *q_obj)
{
    double q[MAX_JOINTS], jac[6][MAX_JOINTS];
    Frames f;
    if (read_angles(self, q_obj, q, "q") < 0)
        return NULL;
    chain_frames(self, q, &f);
    chain_jacobian(self, &f, jac);
    PyObject *out = PyList_New(6);
    if (out == NULL)
        return NULL;
    for (int row = 0; row < 6; row++) {
        PyObject *item = floats_of(jac[row], self->n, 1);
        if (item == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyList_SET_ITEM(out, row, item);
    }
    return out;
}

PyDoc_STRVAR(tool_state_doc,
"tool_state(q, qd)\n--\n\nTool position [m] and linear velocity J_v qd [m/s].");

static PyObject *
Chain_tool_state(ChainObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double q[MAX_JOINTS], qd[MAX_JOINTS], jac[6][MAX_JOINTS], velocity[3] = {0.0, 0.0, 0.0};
    Frames f;
    if (nargs != 2) {
        PyErr_Format(PyExc_TypeError, "tool_state takes 2 arguments, got %zd", nargs);
        return NULL;
    }
    if (read_angles(self, args[0], q, "q") < 0 || read_angles(self, args[1], qd, "qd") < 0)
        return NULL;
    chain_frames(self, q, &f);
    chain_jacobian(self, &f, jac);
    for (int row = 0; row < 3; row++)
        for (Py_ssize_t i = 0; i < self->n; i++)
            velocity[row] += jac[row][i] * qd[i];
    PyObject *p = floats_of(f.position, 3, 0), *v = p == NULL ? NULL : floats_of(velocity, 3, 0);
    if (v == NULL) {
        Py_XDECREF(p);
        return NULL;
    }
    return Py_BuildValue("(NN)", p, v);
}

PyDoc_STRVAR(ik_step_doc,
"ik_step(q, target, rotation, damping, lower, upper, rest, posture_gain, max_step)\n--\n\n"
"One damped-least-squares step from q towards the tool pose, with a pull towards the\n"
"posture rest in the Jacobian's null space and a damping that grows with the error,\n"
"scaled so that no joint moves more than its max_step: the n new joint angles, clipped\n"
"to [lower, upper].");

static PyObject *
Chain_ik_step(ChainObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double q[MAX_JOINTS], target[3], rotation[9], jac[6][MAX_JOINTS], a[MAX_ROWS][MAX_ROWS];
    double error[6], y[6], out[MAX_JOINTS], lower[MAX_JOINTS], upper[MAX_JOINTS];
    double rest[MAX_JOINTS], pull[MAX_JOINTS], max_step[MAX_JOINTS], step[MAX_JOINTS];
    Frames f;
    if (nargs != 9) {
        PyErr_Format(PyExc_TypeError, "ik_step takes 9 arguments, got %zd", nargs);
        return NULL;
    }
    if (read_angles(self, args[0], q, "q") < 0 || read_leading_doubles(args[1], 3, target, "target") < 0
        || read_leading_doubles(args[2], 9, rotation, "rotation") < 0
        || read_angles(self, args[4], lower, "lower") < 0
        || read_angles(self, args[5], upper, "upper") < 0
        || read_angles(self, args[6], rest, "rest") < 0
        || read_angles(self, args[8], max_step, "max_step") < 0)
        return NULL;
    double damping = PyFloat_AsDouble(args[3]);
    if (damping == -1.0 && PyErr_Occurred())
        return NULL;
    double posture_gain = PyFloat_AsDouble(args[7]);
    if (posture_gain == -1.0 && PyErr_Occurred())
        return NULL;
    chain_frames(self, q, &f);
    chain_jacobian(self, &f, jac);
    for (Py_ssize_t k = 0; k < self->n; k++)
        pull[k] = posture_gain * (rest[k] - q[k]);
    for (int k = 0; k < 3; k++) {
        error[k] = target[k] - f.position[k];
        error[3 + k] = 0.0;
    }
    for (int k = 0; k < 3; k++) {
        double current[3] = {f.rotation[k], f.rotation[3 + k], f.rotation[6 + k]};
        double wanted[3] = {rotation[k], rotation[3 + k], rotation[6 + k]}, c[3];
        cross(current, wanted, c);
        for (int row = 0; row < 3; row++)
            error[3 + row] += 0.5 * c[row];
    }
    double diagonal = damping * damping;
    for (int i = 0; i < 6; i++)
        diagonal += 0.5 * error[i] * error[i];
    for (int i = 0; i < 6; i++) {
        double s = 0.0;
        for (Py_ssize_t k = 0; k < self->n; k++)
            s += jac[i][k] * pull[k];
        error[i] -= s;
    }
    for (int i = 0; i < 6; i++) {
        for (int j = 0; j <= i; j++) {
            double s = 0.0;
            for (Py_ssize_t k = 0; k < self->n; k++)
                s += jac[i][k] * jac[j][k];
            a[i][j] = s;
        }
        a[i][i] += diagonal;
    }
    cholesky_solve(6, a, error, y);
    double scale = 1.0;
    for (Py_ssize_t k = 0; k < self->n; k++) {
        double s = pull[k];
        for (int i = 0; i < 6; i++)
            s += jac[i][k] * y[i];
        step[k] = s;
        if (fabs(s) * scale > max_step[k])
            scale = max_step[k] / fabs(s);
    }
    for (Py_ssize_t k = 0; k < self->n; k++) {
        double s = q[k] + scale * step[k];
        out[k] = s < lower[k] ? lower[k] : s > upper[k] ? upper[k] : s;
    }
    return floats_of(out, self->n, 1);
}

static PyObject *
Chain_get_n(ChainObject *self, void *Py_UNUSED(closure))
{
    return PyLong_FromSsize_t(self->n);
}

static PyMethodDef Chain_methods[] = {
    {"fk", (PyCFunction)Chain_fk, METH_O, fk_doc},
    {"jacobian", (PyCFunction)Chain_jacobian, METH_O, jacobian_doc},
    {"tool_state", (PyCFunction)(void (*)(void))Chain_tool_state, METH_FASTCALL,
     tool_state_doc},
    {"ik_step", (PyCFunction)(void (*)(void))Chain_ik_step, METH_FASTCALL, ik_step_doc},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef Chain_getset[] = {
    {"n", (getter)Chain_get_n, NULL, "Number of revolute joints.", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject ChainType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "sandbox.follower._kernel.Chain",
    .tp_doc = "Chain(joints, tool)\n--\n\nKinematics of a serial chain: see "
              "sandbox.follower.kernel.PyChain, which this transcribes.",
    .tp_basicsize = sizeof(ChainObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Chain_init,
    .tp_methods = Chain_methods,
    .tp_getset = Chain_getset,
};

/* ---- Dynamics: PyDynamics's rigid-body dynamics ----------------------------------------- */

typedef struct {
    PyObject_HEAD
    Py_ssize_t n;
    int parent[MAX_JOINTS], prismatic[MAX_JOINTS];
    /* rotation in the parent's frame: p_part + cos q q_part + sin q b_part (revolute) or
     * p_part (prismatic); slide: the axis in the parent's frame */
    double p_part[MAX_JOINTS][9], q_part[MAX_JOINTS][9], b_part[MAX_JOINTS][9];
    double slide[MAX_JOINTS][3], translation[MAX_JOINTS][3], axis[MAX_JOINTS][3];
    double mass[MAX_JOINTS], first_moment[MAX_JOINTS][3], inertia[MAX_JOINTS][9];
    double gravity[3];
} DynamicsObject;

static inline void
mat_t_vec(const double *a, const double *v, double *out)
{
    double r[3];
    for (int i = 0; i < 3; i++)
        r[i] = a[i] * v[0] + a[3 + i] * v[1] + a[6 + i] * v[2];
    memcpy(out, r, sizeof r);
}

static inline void
add3(const double *a, const double *b, double *out)
{
    for (int i = 0; i < 3; i++)
        out[i] = a[i] + b[i];
}

static inline double
dot3(const double *a, const double *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* _shifted_inertia: a body's first moment and inertia in the frame (rotation, r) is in. */
static void
shifted_inertia(const double *rotation, const double *r, double mass, const double *first_moment,
                const double *inertia, double *moment_out, double *inertia_out)
{
    double h[3], turned[9];
    mat_vec(rotation, first_moment, h);
    mat_mul(rotation, inertia, turned);
    double rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
    double rh = r[0] * h[0] + r[1] * h[1] + r[2] * h[2];
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) {
            double s = turned[3 * a] * rotation[3 * b] + turned[3 * a + 1] * rotation[3 * b + 1];
            s += turned[3 * a + 2] * rotation[3 * b + 2];
            if (a == b)
                s += mass * rr + 2.0 * rh;
            inertia_out[3 * a + b] = s - mass * r[a] * r[b] - r[a] * h[b] - h[a] * r[b];
        }
    for (int i = 0; i < 3; i++)
        moment_out[i] = h[i] + mass * r[i];
}

/* PyDynamics._pose: body k's rotation and origin in its parent's frame. */
static void
dynamics_pose(const DynamicsObject *self, Py_ssize_t k, double q, double *rotation, double *origin)
{
    const double *t = self->translation[k];
    if (self->prismatic[k]) {
        const double *a = self->slide[k];
        memcpy(rotation, self->p_part[k], 9 * sizeof(double));
        for (int i = 0; i < 3; i++)
            origin[i] = t[i] + q * a[i];
        return;
    }
    double c = cos(q), s = sin(q);
    const double *p = self->p_part[k], *qq = self->q_part[k], *b = self->b_part[k];
    for (int i = 0; i < 9; i++)
        rotation[i] = p[i] + c * qq[i] + s * b[i];
    memcpy(origin, t, 3 * sizeof(double));
}

static int
Dynamics_init(DynamicsObject *self, PyObject *args, PyObject *kwds)
{
    static char *keywords[] = {"bodies", "gravity", NULL};
    static const char *shape = "a body is (parent, prismatic, rotation, translation, axis, mass, "
                               "first_moment, inertia)";
    PyObject *bodies, *gravity;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OO", keywords, &bodies, &gravity))
        return -1;
    if (read_doubles(gravity, 3, self->gravity, "gravity") < 0)
        return -1;
    PyObject *seq = PySequence_Fast(bodies, "bodies must be a sequence");
    if (seq == NULL)
        return -1;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    if (n > MAX_JOINTS) {
        PyErr_Format(PyExc_ValueError, "a Dynamics has at most %d bodies, got %zd", MAX_JOINTS, n);
        Py_DECREF(seq);
        return -1;
    }
    for (Py_ssize_t k = 0; k < n; k++) {
        PyObject *body = PySequence_Fast(PySequence_Fast_GET_ITEM(seq, k), shape);
        double r0[9];
        const double *a = self->axis[k];
        long parent = -2;
        int prismatic = -1;
        if (body != NULL && PySequence_Fast_GET_SIZE(body) == 8) {
            PyObject **item = PySequence_Fast_ITEMS(body);
            parent = PyLong_AsLong(item[0]);
            prismatic = parent == -1 && PyErr_Occurred() ? -1 : PyObject_IsTrue(item[1]);
            if (prismatic < 0 || read_doubles(item[2], 9, r0, "rotation") < 0
                || read_doubles(item[3], 3, self->translation[k], "translation") < 0
                || read_doubles(item[4], 3, self->axis[k], "axis") < 0
                || (self->mass[k] = PyFloat_AsDouble(item[5]), self->mass[k] == -1.0 && PyErr_Occurred())
                || read_doubles(item[6], 3, self->first_moment[k], "first_moment") < 0
                || read_doubles(item[7], 9, self->inertia[k], "inertia") < 0)
                prismatic = -1;
        }
        if (prismatic < 0) {
            if (body != NULL && !PyErr_Occurred())
                PyErr_SetString(PyExc_ValueError, shape);
            Py_XDECREF(body);
            Py_DECREF(seq);
            return -1;
        }
        Py_DECREF(body);
        if (parent < -1 || parent >= k) {
            PyErr_Format(PyExc_ValueError,
                         "body %zd's parent must be -1 or a body before it, got %ld", k, parent);
            Py_DECREF(seq);
            return -1;
        }
        self->parent[k] = (int)parent;
        self->prismatic[k] = prismatic;
        mat_vec(r0, a, self->slide[k]);
        double p_part[9];
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                p_part[3 * i + j] = self->slide[k][i] * a[j];
        const double skew[9] = {0.0, -a[2], a[1], a[2], 0.0, -a[0], -a[1], a[0], 0.0};
        memcpy(self->p_part[k], prismatic ? r0 : p_part, sizeof p_part);
        for (int i = 0; i < 9; i++)
            self->q_part[k][i] = r0[i] - p_part[i];
        mat_mul(r0, skew, self->b_part[k]);
    }
    Py_DECREF(seq);
    self->n = n;
    return 0;
}

/* Every body's pose in its parent's frame at q (dynamics_pose). */
typedef struct {
    double rotation[MAX_JOINTS][9], origin[MAX_JOINTS][3];
} Poses;

static void
dynamics_poses(const DynamicsObject *self, const double *q, Poses *poses)
{
    for (Py_ssize_t k = 0; k < self->n; k++)
        dynamics_pose(self, k, q[k], poses->rotation[k], poses->origin[k]);
}

/* PyDynamics.bias into tau[0..n), at the poses of q. */
static void
dynamics_bias(const DynamicsObject *self, const Poses *poses, const double *qd, double *tau)
{
    const double (*rotation)[9] = poses->rotation, (*origin)[3] = poses->origin;
    double w[MAX_JOINTS][3], v[MAX_JOINTS][3], dw[MAX_JOINTS][3], dv[MAX_JOINTS][3];
    double moment[MAX_JOINTS][3], force[MAX_JOINTS][3];
    const double zero[3] = {0.0, 0.0, 0.0};
    const double base_dv[3] = {-self->gravity[0], -self->gravity[1], -self->gravity[2]};
    for (Py_ssize_t k = 0; k < self->n; k++) {
        const double *r = origin[k], *rot = rotation[k];
        int parent = self->parent[k];
        const double *w0 = parent < 0 ? zero : w[parent], *v0 = parent < 0 ? zero : v[parent];
        const double *dw0 = parent < 0 ? zero : dw[parent];
        const double *dv0 = parent < 0 ? base_dv : dv[parent];
        double t[3], rate[3];
        mat_t_vec(rot, w0, w[k]);
        cross(w0, r, t);
        add3(v0, t, t);
        mat_t_vec(rot, t, v[k]);
        mat_t_vec(rot, dw0, dw[k]);
        cross(dw0, r, t);
        add3(dv0, t, t);
        mat_t_vec(rot, t, dv[k]);
        const double *a = self->axis[k];
        for (int i = 0; i < 3; i++)
            rate[i] = a[i] * qd[k];
        if (self->prismatic[k]) {
            add3(v[k], rate, v[k]);
            cross(w[k], rate, t);
            add3(dv[k], t, dv[k]);
        }
        else {
            add3(w[k], rate, w[k]);
            cross(w[k], rate, t);
            add3(dw[k], t, dw[k]);
            cross(v[k], rate, t);
            add3(dv[k], t, dv[k]);
        }
        double m = self->mass[k];
        const double *h = self->first_moment[k], *inertia = self->inertia[k];
        double angular[3], linear[3], hw[3], u[3], x[3];
        mat_vec(inertia, w[k], angular);
        cross(h, v[k], t);
        add3(angular, t, angular);
        cross(h, w[k], hw);
        for (int i = 0; i < 3; i++)
            linear[i] = m * v[k][i] - hw[i];
        mat_vec(inertia, dw[k], u);
        cross(h, dv[k], t);
        add3(u, t, u);
        cross(w[k], angular, x);
        cross(v[k], linear, t);
        add3(x, t, x);
        add3(u, x, moment[k]);
        cross(h, dw[k], u);
        cross(w[k], linear, x);
        for (int i = 0; i < 3; i++)
            force[k][i] = m * dv[k][i] - u[i] + x[i];
    }
    for (Py_ssize_t k = self->n - 1; k >= 0; k--) {
        tau[k] = dot3(self->axis[k], self->prismatic[k] ? force[k] : moment[k]);
        int parent = self->parent[k];
        if (parent >= 0) {
            double turned[3], t[3], u[3];
            mat_vec(rotation[k], force[k], turned);
            add3(force[parent], turned, force[parent]);
            mat_vec(rotation[k], moment[k], t);
            cross(origin[k], turned, u);
            add3(t, u, t);
            add3(moment[parent], t, moment[parent]);
        }
    }
}

PyDoc_STRVAR(bias_doc,
"bias(q, qd)\n--\n\n"
"Joint forces at zero acceleration, h(q, qdot), by recursive Newton-Euler: see\n"
"sandbox.follower.kernel.PyDynamics.bias, which this transcribes.");

static PyObject *
Dynamics_bias(DynamicsObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double q[MAX_JOINTS], qd[MAX_JOINTS], tau[MAX_JOINTS];
    if (nargs != 2) {
        PyErr_Format(PyExc_TypeError, "bias takes 2 arguments, got %zd", nargs);
        return NULL;
    }
    if (read_leading_doubles(args[0], self->n, q, "q") < 0
        || read_leading_doubles(args[1], self->n, qd, "qd") < 0)
        return NULL;
    Poses poses;
    dynamics_poses(self, q, &poses);
    dynamics_bias(self, &poses, qd, tau);
    return floats_of(tau, self->n, 1);
}

/* PyDynamics.mass_matrix into out[0..n)[0..n), at the poses of q. */
static void
dynamics_mass_matrix(const DynamicsObject *self, const Poses *poses, double out[][MAX_JOINTS])
{
    Py_ssize_t n = self->n;
    const double (*rotation)[9] = poses->rotation, (*origin)[3] = poses->origin;
    double mass[MAX_JOINTS], moment[MAX_JOINTS][3], inertia[MAX_JOINTS][9];
    for (Py_ssize_t i = 0; i < n; i++)
        for (Py_ssize_t j = 0; j < n; j++)
            out[i][j] = 0.0; /* siblings' entries */
    memcpy(mass, self->mass, sizeof mass);
    memcpy(moment, self->first_moment, sizeof moment);
    memcpy(inertia, self->inertia, sizeof inertia);
    for (Py_ssize_t k = n - 1; k >= 0; k--) {
        int parent = self->parent[k];
        if (parent >= 0) {
            double h[3], j[9];
            shifted_inertia(rotation[k], origin[k], mass[k], moment[k], inertia[k], h, j);
            mass[parent] += mass[k];
            add3(moment[parent], h, moment[parent]);
            for (int i = 0; i < 9; i++)
                inertia[parent][i] = inertia[parent][i] + j[i];
        }
    }
    for (Py_ssize_t k = 0; k < n; k++) {
        const double *a = self->axis[k], *h = moment[k];
        double m = mass[k], torque[3], force[3], t[3];
        if (self->prismatic[k]) {
            cross(h, a, torque);
            for (int i = 0; i < 3; i++)
                force[i] = m * a[i];
        }
        else {
            mat_vec(inertia[k], a, torque);
            cross(a, h, force);
        }
        out[k][k] = dot3(a, self->prismatic[k] ? force : torque);
        Py_ssize_t body = k;
        while (self->parent[body] >= 0) {
            mat_vec(rotation[body], force, force);
            mat_vec(rotation[body], torque, torque);
            cross(origin[body], force, t);
            add3(torque, t, torque);
            body = self->parent[body];
            out[k][body] = out[body][k]
                = dot3(self->axis[body], self->prismatic[body] ? force : torque);
        }
    }
}

PyDoc_STRVAR(mass_matrix_doc,
"mass_matrix(q)\n--\n\n"
"The joint-space mass matrix M(q), n tuples of n, by the composite-rigid-body algorithm:\n"
"see sandbox.follower.kernel.PyDynamics.mass_matrix, which this transcribes.");

static PyObject *
Dynamics_mass_matrix(DynamicsObject *self, PyObject *q_obj)
{
    Py_ssize_t n = self->n;
    double q[MAX_JOINTS], out[MAX_JOINTS][MAX_JOINTS];
    if (read_leading_doubles(q_obj, n, q, "q") < 0)
        return NULL;
    Poses poses;
    dynamics_poses(self, q, &poses);
    dynamics_mass_matrix(self, &poses, out);
    /* n rows, as tuples (allocated from their free list); M[i][j] and M[j][i] share a float */
    PyObject *rows = PyTuple_New(n);
    if (rows == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *row = PyTuple_New(n);
        if (row == NULL) {
            Py_DECREF(rows);
            return NULL;
        }
        PyTuple_SET_ITEM(rows, i, row);
    }
    for (Py_ssize_t i = 0; i < n; i++)
        for (Py_ssize_t j = 0; j <= i; j++) {
            PyObject *item = PyFloat_FromDouble(out[i][j]);
            if (item == NULL) {
                Py_DECREF(rows);
                return NULL;
            }
            PyTuple_SET_ITEM(PyTuple_GET_ITEM(rows, i), j, item);
            if (j != i) {
                Py_INCREF(item);
                PyTuple_SET_ITEM(PyTuple_GET_ITEM(rows, j), i, item);
            }
        }
    return rows;
}

PyDoc_STRVAR(dynamics_stable_pd_doc,
"stable_pd(kp, kd, q_target, q, qd_target, qd, limit, dt)\n--\n\n"
"stable_pd on this model's mass matrix and bias at (q, qd), without building them as\n"
"Python objects: see sandbox.follower.kernel.PyDynamics.stable_pd.");

static PyObject *
Dynamics_stable_pd(DynamicsObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    /* pd_torques' inputs: these arguments into these slots, q and qd (3, 5) read whole
     * below, the bias (6) this model's */
    static const char *names[5] = {"kp", "kd", "q_target", "qd_target", "limit"};
    static const int arg[5] = {0, 1, 2, 4, 6}, slot[5] = {0, 1, 2, 4, 7};
    double vec[8][MAX_JOINTS], mass[MAX_JOINTS][MAX_JOINTS], q[MAX_JOINTS], qd[MAX_JOINTS];
    double tau[MAX_JOINTS];
    if (nargs != 8) {
        PyErr_Format(PyExc_TypeError, "stable_pd takes 8 arguments, got %zd", nargs);
        return NULL;
    }
    Py_ssize_t n = PySequence_Size(args[0]);
    if (n < 0)
        return NULL;
    if (n > self->n) {
        PyErr_Format(PyExc_ValueError, "stable_pd takes at most %zd joints, got %zd", self->n, n);
        return NULL;
    }
    double dt = PyFloat_AsDouble(args[7]);
    if (dt == -1.0 && PyErr_Occurred())
        return NULL;
    /* all the model's joints (M and h need them); the PD's first n come from them */
    if (read_leading_doubles(args[3], self->n, q, "q") < 0
        || read_leading_doubles(args[5], self->n, qd, "qd") < 0)
        return NULL;
    memcpy(vec[3], q, n * sizeof(double));
    memcpy(vec[5], qd, n * sizeof(double));
    for (int i = 0; i < 5; i++)
        if (read_leading_doubles(args[arg[i]], n, vec[slot[i]], names[i]) < 0)
            return NULL;
    Poses poses; /* shared by M and h, as they are at the same q */
    dynamics_poses(self, q, &poses);
    dynamics_mass_matrix(self, &poses, mass);
    dynamics_bias(self, &poses, qd, vec[6]);
    pd_torques(n, mass, vec, dt, tau);
    return floats_of(tau, n, 1);
}

static PyObject *
Dynamics_get_n(DynamicsObject *self, void *Py_UNUSED(closure))
{
    return PyLong_FromSsize_t(self->n);
}

static PyMethodDef Dynamics_methods[] = {
    {"bias", (PyCFunction)(void (*)(void))Dynamics_bias, METH_FASTCALL, bias_doc},
    {"mass_matrix", (PyCFunction)Dynamics_mass_matrix, METH_O, mass_matrix_doc},
    {"stable_pd", (PyCFunction)(void (*)(void))Dynamics_stable_pd, METH_FASTCALL,
     dynamics_stable_pd_doc},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef Dynamics_getset[] = {
    {"n", (getter)Dynamics_get_n, NULL, "Number of bodies (joints).", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject DynamicsType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "sandbox.follower._kernel.Dynamics",
    .tp_doc = "Dynamics(bodies, gravity)\n--\n\nRigid-body dynamics of a tree of joints: see "
              "sandbox.follower.kernel.PyDynamics, which this transcribes.",
    .tp_basicsize = sizeof(DynamicsObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Dynamics_init,
    .tp_methods = Dynamics_methods,
    .tp_getset = Dynamics_getset,
};

static PyMethodDef methods[] = {
    {"stable_pd", (PyCFunction)(void (*)(void))stable_pd, METH_FASTCALL, stable_pd_doc},
    {"rate", (PyCFunction)(void (*)(void))rate, METH_FASTCALL, rate_doc},
    {NULL, NULL, 0, NULL},
};

static int
module_exec(PyObject *mod)
{
    PyTypeObject *types[2] = {&ChainType, &DynamicsType};
    const char *names[2] = {"Chain", "Dynamics"};
    for (int i = 0; i < 2; i++) {
        if (PyType_Ready(types[i]) < 0)
            return -1;
        Py_INCREF(types[i]);
        if (PyModule_AddObject(mod, names[i], (PyObject *)types[i]) < 0) {
            Py_DECREF(types[i]);
            return -1;
        }
    }
    return 0;
}

static PyModuleDef_Slot module_slots[] = {
    {Py_mod_exec, module_exec},
    {0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "sandbox.follower._kernel",
    .m_doc = "The follower's per-tick arithmetic in C (sandbox.follower.kernel).",
    .m_size = 0,
    .m_methods = methods,
    .m_slots = module_slots,
};

PyMODINIT_FUNC
PyInit__kernel(void)
{
    return PyModuleDef_Init(&module);
}
