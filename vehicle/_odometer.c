/*
 * The front-wheel odometer's per-interval loops, compiled: see vehicle/odometry.py,
 * DifferentialOdometer._window_kappas and _exact_steps.
 *
 * Why by hand: both must stay bit-identical to the per-frame DifferentialOdometer.update, and
 * neither is a numpy expression. The trailing window's running sums are updated one interval
 * at a time (add the new increments, drop the oldest while the rest still spans the window),
 * so their rounding depends on that order (no cumsum); the exact increments need math.hypot,
 * which is not libm's hypot (np.hypot differs from it in the last bit now and then). In Python
 * the two loops cost ~0.5 us per wheel pulse frame, 7-8 ms of the ~0.29 s a 300 s drive takes
 * at 10 Hz GNSS (target: >= 1000x real time). Here: the same IEEE double operations in the
 * same order, nothing else: no -ffast-math, and pyproject.toml compiles it with
 * -ffp-contract=off so no product is fused into a sum (the hypot below relies on it). Plain C
 * through the buffer protocol needs neither numpy's headers nor a runtime.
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
 *
 * exact_steps(dl, dr, kappa, a, b, out_s, out_phi) -> None
 *
 * The exact front-wheel increments of each interval for a given curvature (wheel_gains):
 * f_L = hypot(1 - a k, b k), f_R = hypot(1 + a k, b k), out_s = (dl + dr) / (f_L + f_R),
 * out_phi = (dr - dl) (f_L + f_R) / (4 a); all arrays C-contiguous float64 of one length.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <float.h>
#include <math.h>
#include <string.h>

#include "_buffers.h"

/*
 * math.hypot(x, y) to the last bit: CPython (3.10 on, Modules/mathmodule.c vector_norm)
 * scales by a power of two so the larger value lies in [0.5, 1), sums the exact squares
 * (the rounding error of each product from fma) and 1.0 with compensation, and corrects the
 * square root by one Newton step in the same extended arithmetic. odometry.py's tests compare
 * this with math.hypot itself, so a CPython that computed it otherwise would be caught.
 */
static double python_hypot(double x, double y)
{
    x = fabs(x);
    y = fabs(y);
    double max = 0.0;
    if (x > max)
        max = x;
    if (y > max)
        max = y;
    if (isinf(max))
        return max;
    if (isnan(x) || isnan(y))
        return NAN;
    if (max == 0.0)
        return max;
    int exponent;
    frexp(max, &exponent);
    if (exponent < -1023) /* the scale 2^-exponent would overflow: subnormals made normal */
        return DBL_MIN * python_hypot(x / DBL_MIN, y / DBL_MIN);
    const double scale = ldexp(1.0, -exponent);
    const double v[2] = {x * scale, y * scale}; /* exact: a power of two */
    double csum = 1.0, frac1 = 0.0, frac2 = 0.0;
    for (int i = 0; i < 2; i++) {
        double square = v[i] * v[i];
        frac1 += fma(v[i], v[i], -square); /* the square's rounding error, exactly */
        double sum = csum + square;         /* |csum| >= |square|: Fast2Sum */
        frac2 += (csum - sum) + square;
        csum = sum;
    }
    double h = sqrt(csum - 1.0 + (frac1 + frac2));
    double square = -h * h;
    frac1 += fma(-h, h, -square);
    double sum = csum + square;
    frac2 += (csum - sum) + square;
    csum = sum;
    h += (csum - 1.0 + (frac1 + frac2)) / (2.0 * h);
    return h / scale;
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

static PyObject *exact_steps(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *odl, *odr, *okappa, *oout_s, *oout_phi;
    double a, b;
    if (!PyArg_ParseTuple(args, "OOOddOO", &odl, &odr, &okappa, &a, &b, &oout_s, &oout_phi))
        return NULL;
    Py_buffer bdl, bdr, bk, bs, bphi;
    Py_buffer *all[] = {&bdl, &bdr, &bk, &bs, &bphi};
    int got = 0;
    PyObject *result = NULL;
    if (!get_doubles(odl, &bdl, -1, 0, "dl")) goto done;
    got++;
    Py_ssize_t n = bdl.len / 8;
    if (!get_doubles(odr, &bdr, n, 0, "dr")) goto done;
    got++;
    if (!get_doubles(okappa, &bk, n, 0, "kappa")) goto done;
    got++;
    if (!get_doubles(oout_s, &bs, n, 1, "out_s")) goto done;
    got++;
    if (!get_doubles(oout_phi, &bphi, n, 1, "out_phi")) goto done;
    got++;

    const double *dl = bdl.buf, *dr = bdr.buf, *kappa = bk.buf;
    double *out_s = bs.buf, *out_phi = bphi.buf;
    const double four_a = 4.0 * a;
    for (Py_ssize_t i = 0; i < n; i++) {
        const double ak = a * kappa[i], bk_ = b * kappa[i];
        const double gain = python_hypot(1.0 - ak, bk_) + python_hypot(1.0 + ak, bk_);
        out_s[i] = (dl[i] + dr[i]) / gain;
        out_phi[i] = (dr[i] - dl[i]) * gain / four_a;
    }
    result = Py_NewRef(Py_None);
done:
    for (int i = 0; i < got; i++)
        PyBuffer_Release(all[i]);
    return result;
}

static PyMethodDef methods[] = {
    {"window_sums", window_sums, METH_VARARGS,
     "The front-wheel odometer's trailing window sums over many intervals (see the source)."},
    {"exact_steps", exact_steps, METH_VARARGS,
     "The exact front-wheel increments for given curvatures, as math.hypot (see the source)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_odometer",
    "The front-wheel odometer's compiled loops (vehicle.odometry).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__odometer(void)
{
    return PyModule_Create(&module);
}
