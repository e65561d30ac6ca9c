/*
 * What the package's C extensions (sandbox/safety/_kernel.c, sandbox/follower/_kernel.c)
 * share: the floating-point contract that keeps them on the floats of the Python code they
 * transcribe, and Python numbers to C doubles and back. Include after <Python.h> and the C
 * headers, before any function of the extension.
 */
#ifndef SANDBOX_FLOATS_H
#define SANDBOX_FLOATS_H

/* Python rounds every operation to double: no fused multiply-add may merge two operations
 * (a * b + c rounded once), in this header or in the file that includes it. The pragma holds
 * for the rest of the translation unit. */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#endif

/* The first n numbers of a sequence into out[0..n): exactly n of them when exact, at least
 * n otherwise. -1 with an exception set on failure. */
static inline int
read_n_doubles(PyObject *obj, Py_ssize_t n, double *out, const char *what, int exact)
{
    PyObject *seq = PySequence_Fast(obj, "");
    if (seq == NULL) {
        PyErr_Format(PyExc_TypeError, "%s must be a sequence of %zd numbers", what, n);
        return -1;
    }
    Py_ssize_t size = PySequence_Fast_GET_SIZE(seq);
    if (exact ? size != n : size < n) {
        PyErr_Format(PyExc_ValueError, "%s must have %s%zd numbers, got %zd", what,
                     exact ? "" : "at least ", n, size);
        Py_DECREF(seq);
        return -1;
    }
    PyObject **items = PySequence_Fast_ITEMS(seq);
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(items[i]);
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(seq);
            return -1;
        }
    }
    Py_DECREF(seq);
    return 0;
}

/* A sequence of exactly n numbers into out[0..n). */
static inline int
read_doubles(PyObject *obj, Py_ssize_t n, double *out, const char *what)
{
    return read_n_doubles(obj, n, out, what, 1);
}

/* The first n numbers of a sequence of at least n into out[0..n) (e.g. the arm's joints of
 * a list that has the fingers' after them). */
static inline int
read_leading_doubles(PyObject *obj, Py_ssize_t n, double *out, const char *what)
{
    return read_n_doubles(obj, n, out, what, 0);
}

/* n doubles as a new tuple (as_list 0) or list (as_list 1) of floats; NULL on failure. */
static inline PyObject *
floats_of(const double *values, Py_ssize_t n, int as_list)
{
    PyObject *out = as_list ? PyList_New(n) : PyTuple_New(n);
    if (out == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *item = PyFloat_FromDouble(values[i]);
        if (item == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        if (as_list)
            PyList_SET_ITEM(out, i, item);
        else
            PyTuple_SET_ITEM(out, i, item);
    }
    return out;
}

#endif
