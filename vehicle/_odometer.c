/*
 * The odometer's arithmetic, compiled: the only implementation of the front-wheel formulas and
 * of the dead reckoning in trasse (vehicle/odometry.py wraps them; tests/oracles/ holds the
 * plain-Python statements of the same formulas the tests check these against, bit for bit).
 *
 * Why by hand: the per-frame odometer and its batch path must give the same floats, and none
 * of these loops is a numpy expression. The trailing window's running sums are updated one
 * interval at a time (add the new increments, drop the oldest while the rest still spans the
 * window), so their rounding depends on that order (no cumsum); the exact increments need
 * CPython's math.hypot, which is not libm's hypot (np.hypot differs from it in the last bit
 * now and then); a per-frame caller pays Python's cost per operation, ~0.5 us a frame in the
 * odometer alone. Here: IEEE double operations in a fixed order, nothing else: no
 * -ffast-math, and pyproject.toml compiles it with -ffp-contract=off so no product is fused
 * into a sum (the hypot below relies on it). Plain C through the buffer protocol needs
 * neither numpy's headers nor a runtime. Arrays are C-contiguous float64 throughout.
 *
 * curvature(left, right, a, b) -> kappa
 * curvatures(left, right, a, b, out) -> None
 *
 * The exact steered-front-wheel formulas (Czommer 2000 §4.2, R_L,R = sqrt((R_h -+ a)^2 + b^2))
 * solved for the curvature kappa = 1/R_h of the rear-axle centre (positive left) from the two
 * wheels' signed travel: with S = l^2 + r^2 and D = (l - r)(l + r) the larger root of
 * D R_h^2 - 2 a S R_h + D (a^2 + b^2) = 0, rationalised so it is regular at D = 0:
 * kappa = -D / (a S + W), W = sqrt(max(a^2 S^2 - D^2 (a^2 + b^2), 0)); 0 when a S + W is 0.
 * b = 0 gives the rear-wheel formula (r - l) / (a (l + r)).
 *
 * exact_step(dl, dr, kappa, a, b) -> (ds, dphi)
 * exact_steps(dl, dr, kappa, a, b, out_s, out_phi) -> None
 *
 * The exact increments of the rear-axle centre for a given curvature (vehicle.odometry
 * wheel_gains): f_L = hypot(1 - a k, b k), f_R = hypot(1 + a k, b k),
 * ds = (dl + dr) / (f_L + f_R), dphi = (dr - dl) (f_L + f_R) / (4 a).
 *
 * window_sums(left, right, start, sum_left, sum_right, limit, out_left, out_right)
 *     -> (head, sum_left, sum_right)
 *
 * left, right: the trailing window's increments [start items kept from earlier calls, then
 * the new ones]; sum_left/right: the running sums over left/right[:start]; out_left/right
 * (writable, one per new item) receive the sums after each new item. An item is dropped from
 * the front while more than one is in the window and |(sum_l - old_l) + sum_r - old_r| >=
 * limit (limit = twice the window length: the same test as |rest| / 2 >= window, both
 * halvings exact). head: the first item still in the window.
 *
 * dead_reckoning(ds, dphi, lo, hi, (distance, turn, x, y, phi, driven, raw_turn, wheel),
 *                scale, turn_per_m) -> (distance, turn, x, y, phi, driven, raw_turn, wheel)
 * track(chord, dphi, x0, y0, phi0, out_x, out_y, out_phi) -> None
 *
 * Dead reckoning with chord headings (Czommer 2000 §5.1, §8.2): each interval's chord points
 * along the mean of its end headings, x += s cos(phi + dphi / 2), y += s sin(phi + dphi / 2),
 * phi += dphi, with the C library's cos and sin (those Python's math module calls).
 * dead_reckoning is the GNSS gate's form: rows lo:hi of the lists ds and dphi (the matcher's
 * history columns), s = ds * scale, each dphi less turn_per_m * |ds| (the odometry's heading
 * drift per metre: a left/right wheel scale difference), with the interval's sums
 * distance += ds, turn += that dphi, driven += |s|, and the uncorrected ones the drift is
 * learnt from, raw_turn += dphi, wheel += |ds| (step by step, so that the sums do not depend
 * on how the rows are split into calls). track is the whole-drive form: out_x/y/phi (one longer than chord and dphi)
 * receive the poses from (x0, y0, phi0) on.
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
 * square root by one Newton step in the same extended arithmetic. The tests compare this with
 * math.hypot itself, so a CPython that computed it otherwise would be caught.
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

/* The front-wheel curvature (see the top). */
static double front_curvature(double l, double r, double a, double b)
{
    const double total = l + r;
    const double s = l * l + r * r;
    const double d = (l - r) * total; /* not l*l - r*r: no cancellation near D = 0 */
    const double radicand = a * a * s * s - d * d * (a * a + b * b);
    /* a negative radicand (noise in a tight curve) is 0; NaN stays NaN */
    const double w = sqrt(radicand < 0.0 ? 0.0 : radicand);
    const double denom = a * s + w;
    return denom > 0.0 ? -d / denom : 0.0;
}

/* The exact increments for a given curvature (see the top). */
static void exact(double dl, double dr, double kappa, double a, double b, double *ds,
                  double *dphi)
{
    const double ak = a * kappa, bk = b * kappa;
    const double gain = python_hypot(1.0 - ak, bk) + python_hypot(1.0 + ak, bk);
    *ds = (dl + dr) / gain;
    *dphi = (dr - dl) * gain / (4.0 * a);
}

/* One dead-reckoning interval with its chord heading (see the top). */
static void chord_step(double s, double dphi, double *x, double *y, double *phi)
{
    const double mid = *phi + 0.5 * dphi;
    *x += s * cos(mid);
    *y += s * sin(mid);
    *phi += dphi;
}

static int doubles_of(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t want,
                      const char *name, double *out)
{
    if (nargs != want) {
        PyErr_Format(PyExc_TypeError, "%s() takes %zd arguments (%zd given)", name, want, nargs);
        return 0;
    }
    for (Py_ssize_t i = 0; i < want; i++)
        if (!as_double(args[i], &out[i]))
            return 0;
    return 1;
}

static PyObject *curvature(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    double v[4];
    if (!doubles_of(args, nargs, 4, "curvature", v))
        return NULL;
    return PyFloat_FromDouble(front_curvature(v[0], v[1], v[2], v[3]));
}

static PyObject *curvatures(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *oleft, *oright, *oout;
    double a, b;
    if (!PyArg_ParseTuple(args, "OOddO", &oleft, &oright, &a, &b, &oout))
        return NULL;
    const array_arg spec[] = {{oleft, "left", 0, 0}, {oright, "right", 0, 0}, {oout, "out", 1, 0}};
    Py_buffer v[3];
    if (!get_arrays(spec, v, 3, -1))
        return NULL;
    const double *left = v[0].buf, *right = v[1].buf;
    double *out = v[2].buf;
    for (Py_ssize_t i = 0, n = v[0].len / 8; i < n; i++)
        out[i] = front_curvature(left[i], right[i], a, b);
    release_arrays(v, 3);
    Py_RETURN_NONE;
}

static PyObject *exact_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    double v[5], ds, dphi;
    if (!doubles_of(args, nargs, 5, "exact_step", v))
        return NULL;
    exact(v[0], v[1], v[2], v[3], v[4], &ds, &dphi);
    return Py_BuildValue("(dd)", ds, dphi);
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
    const array_arg in[] = {{oleft, "left", 0, 0}, {oright, "right", 0, 0}};
    const array_arg out[] = {{oout_l, "out_left", 1, 0}, {oout_r, "out_right", 1, 0}};
    Py_buffer v[4];
    if (!get_arrays(in, v, 2, -1))
        return NULL;
    const Py_ssize_t n = v[0].len / 8;
    if (start < 0 || start > n) {
        PyErr_Format(PyExc_ValueError, "start %zd outside 0..%zd", start, n);
        release_arrays(v, 2);
        return NULL;
    }
    if (!get_arrays(out, &v[2], 2, n - start)) {
        release_arrays(v, 2);
        return NULL;
    }
    const double *left = v[0].buf, *right = v[1].buf;
    double *out_l = v[2].buf, *out_r = v[3].buf;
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
    release_arrays(v, 4);
    return Py_BuildValue("ndd", head, sl, sr);
}

static PyObject *exact_steps(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *odl, *odr, *okappa, *oout_s, *oout_phi;
    double a, b;
    if (!PyArg_ParseTuple(args, "OOOddOO", &odl, &odr, &okappa, &a, &b, &oout_s, &oout_phi))
        return NULL;
    const array_arg spec[] = {{odl, "dl", 0, 0}, {odr, "dr", 0, 0}, {okappa, "kappa", 0, 0},
                              {oout_s, "out_s", 1, 0}, {oout_phi, "out_phi", 1, 0}};
    Py_buffer v[5];
    if (!get_arrays(spec, v, 5, -1))
        return NULL;
    const double *dl = v[0].buf, *dr = v[1].buf, *kappa = v[2].buf;
    double *out_s = v[3].buf, *out_phi = v[4].buf;
    for (Py_ssize_t i = 0, n = v[0].len / 8; i < n; i++)
        exact(dl[i], dr[i], kappa[i], a, b, &out_s[i], &out_phi[i]);
    release_arrays(v, 5);
    Py_RETURN_NONE;
}

static PyObject *dead_reckoning(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *lds, *ldphi;
    Py_ssize_t lo, hi;
    double distance, turn, x, y, phi, driven, raw_turn, wheel, scale, turn_per_m;
    if (!PyArg_ParseTuple(args, "O!O!nn(dddddddd)dd", &PyList_Type, &lds, &PyList_Type, &ldphi,
                          &lo, &hi, &distance, &turn, &x, &y, &phi, &driven, &raw_turn, &wheel,
                          &scale, &turn_per_m))
        return NULL;
    if (lo < 0 || hi > PyList_GET_SIZE(lds) || hi > PyList_GET_SIZE(ldphi)) {
        PyErr_SetString(PyExc_IndexError, "dead_reckoning: rows lo:hi outside the lists");
        return NULL;
    }
    for (Py_ssize_t k = lo; k < hi; k++) {
        double d, a;
        if (!as_double(PyList_GET_ITEM(lds, k), &d) || !as_double(PyList_GET_ITEM(ldphi, k), &a))
            return NULL;
        raw_turn += a;
        wheel += fabs(d);
        if (turn_per_m != 0.0)
            a -= turn_per_m * fabs(d);
        distance += d;
        turn += a;
        const double scaled = d * scale;
        chord_step(scaled, a, &x, &y, &phi);
        driven += fabs(scaled);
    }
    return Py_BuildValue("(dddddddd)", distance, turn, x, y, phi, driven, raw_turn, wheel);
}

static PyObject *track(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *ochord, *odphi, *ox, *oy, *ophi;
    double x, y, phi;
    if (!PyArg_ParseTuple(args, "OOdddOOO", &ochord, &odphi, &x, &y, &phi, &ox, &oy, &ophi))
        return NULL;
    const array_arg spec[] = {{ochord, "chord", 0, 0}, {odphi, "dphi", 0, 0},
                              {ox, "out_x", 1, 1}, {oy, "out_y", 1, 1}, {ophi, "out_phi", 1, 1}};
    Py_buffer v[5];
    if (!get_arrays(spec, v, 5, -1))
        return NULL;
    const double *chord = v[0].buf, *dphi = v[1].buf;
    double *out_x = v[2].buf, *out_y = v[3].buf, *out_phi = v[4].buf;
    out_x[0] = x;
    out_y[0] = y;
    out_phi[0] = phi;
    for (Py_ssize_t i = 0, n = v[0].len / 8; i < n; i++) {
        chord_step(chord[i], dphi[i], &x, &y, &phi);
        out_x[i + 1] = x;
        out_y[i + 1] = y;
        out_phi[i + 1] = phi;
    }
    release_arrays(v, 5);
    Py_RETURN_NONE;
}

#define FAST(fn) (PyCFunction)(void (*)(void))(fn)

static PyMethodDef methods[] = { /* the contracts: the top of this file */
    {"curvature", FAST(curvature), METH_FASTCALL, "curvature(left, right, a, b) -> kappa"},
    {"curvatures", curvatures, METH_VARARGS, "curvatures(left, right, a, b, out)"},
    {"exact_step", FAST(exact_step), METH_FASTCALL,
     "exact_step(dl, dr, kappa, a, b) -> (ds, dphi)"},
    {"exact_steps", exact_steps, METH_VARARGS,
     "exact_steps(dl, dr, kappa, a, b, out_s, out_phi)"},
    {"window_sums", window_sums, METH_VARARGS, "window_sums(left, right, start, sum_left, "
     "sum_right, limit, out_left, out_right) -> (head, sum_left, sum_right)"},
    {"dead_reckoning", dead_reckoning, METH_VARARGS, "dead_reckoning(ds, dphi, lo, hi, (distance, "
     "turn, x, y, phi, driven, raw_turn, wheel), scale, turn_per_m) -> the same eight"},
    {"track", track, METH_VARARGS, "track(chord, dphi, x0, y0, phi0, out_x, out_y, out_phi)"},
    {NULL, NULL, 0, NULL},
};

TRASSE_MODULE(_odometer, "The odometer's compiled arithmetic (see vehicle.odometry).", methods)
