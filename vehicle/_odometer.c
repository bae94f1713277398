/*
 * The front-wheel odometer's trailing curvature window replayed over many intervals,
 * compiled: see vehicle/odometry.py, DifferentialOdometer._window_kappas.
 *
 * Why by hand: the window's running sums are updated one interval at a time (add the new
 * increments, drop the oldest while the rest still spans the window), and their rounding
 * depends on that order, so they cannot be a numpy cumsum and must stay bit-identical to the
 * per-frame DifferentialOdometer.update. In Python the loop cost ~0.5-1 us per CAN frame, a
 * few percent of the 10 Hz pipeline's budget (issue 8: >= 1000x real time). The same IEEE
 * double additions in the same order, nothing else: no -ffast-math, and pyproject.toml
 * compiles it with -ffp-contract=off (there is no multiplication to fuse, but no compiler
 * may reorder what is here). Plain C through the buffer protocol needs neither numpy's
 * headers nor a runtime.
 *
 * window_sums(left, right, start, sum_left, sum_right, limit, out_left, out_right)
 *     -> (head, sum_left, sum_right)
 *
 * left, right: the window's increments [start items kept from earlier calls, then the new
 * ones], C-contiguous float64; sum_left/right: the running sums over left/right[:start];
 * out_left/right (writable, one per new item) receive the sums after each new item. An item
 * is dropped from the front while more than one is in the window and
 * |(sum_l - old_l) + sum_r - old_r| >= limit (limit = twice the window length: the same test
 * as |rest| / 2 >= window, both halvings exact). head: the first item still in the window.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

/* One read-only or writable float64 buffer of the expected length (-1: any). */
static int get_doubles(PyObject *obj, Py_buffer *view, Py_ssize_t n, int writable,
                       const char *name)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0)
        return 0;
    if (view->itemsize != 8 || !view->format || strcmp(view->format, "d") != 0 ||
        (n >= 0 && view->len / 8 != n)) {
        PyErr_Format(PyExc_TypeError, "%s: a contiguous float64 array of %zd values expected",
                     name, n);
        PyBuffer_Release(view);
        return 0;
    }
    return 1;
}

static PyObject *window_sums(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *oleft, *oright, *oout_l, *oout_r;
    Py_ssize_t start;
    double sl, sr, limit;
    if (!PyArg_ParseTuple(args, "OOndddOO", &oleft, &oright, &start, &sl, &sr, &limit,
                          &oout_l, &oout_r))
        return NULL;
    Py_buffer bl, br, bol, bor;
    Py_buffer *all[] = {&bl, &br, &bol, &bor};
    int got = 0;
    PyObject *result = NULL;
    if (!get_doubles(oleft, &bl, -1, 0, "left")) goto done;
    got++;
    Py_ssize_t n = bl.len / 8;
    if (start < 0 || start > n) {
        PyErr_Format(PyExc_ValueError, "start %zd outside 0..%zd", start, n);
        goto done;
    }
    if (!get_doubles(oright, &br, n, 0, "right")) goto done;
    got++;
    if (!get_doubles(oout_l, &bol, n - start, 1, "out_left")) goto done;
    got++;
    if (!get_doubles(oout_r, &bor, n - start, 1, "out_right")) goto done;
    got++;

    const double *left = bl.buf, *right = br.buf;
    double *out_l = bol.buf, *out_r = bor.buf;
    Py_ssize_t head = 0;
    for (Py_ssize_t j = start; j < n; j++) {
        sl += left[j];
        sr += right[j];
        while (head < j) {
            double old_l = left[head], old_r = right[head];
            if (fabs(sl - old_l + sr - old_r) < limit)
                break;
            head++;
            sl -= old_l;
            sr -= old_r;
        }
        out_l[j - start] = sl;
        out_r[j - start] = sr;
    }
    result = Py_BuildValue("ndd", head, sl, sr);
done:
    for (int i = 0; i < got; i++)
        PyBuffer_Release(all[i]);
    return result;
}

static PyMethodDef methods[] = {
    {"window_sums", window_sums, METH_VARARGS,
     "The front-wheel odometer's trailing window sums over many intervals (see the source)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_odometer",
    "The front-wheel odometer's compiled window loop (vehicle.odometry).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__odometer(void)
{
    return PyModule_Create(&module);
}
