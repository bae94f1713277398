/*
 * The online matcher's innermost loops, compiled (the speed target: 1,000x real time for
 * 50 Hz wheel pulses and 10 Hz GNSS, where Python's per-operation cost dominates).
 *
 * Why by hand: no library does either loop. numpy costs more per call than these loops do
 * per sample (a few hundred samples per fit, five steps per odometry run); scipy's
 * least-squares solvers call back into Python every iteration; a JIT (numba) costs 140 MB of
 * resident memory for LLVM, half the embedded box's budget. Plain C on Python objects and
 * the buffer protocol needs neither numpy's headers nor a runtime. The build is required
 * (pyproject.toml); both loops are the only implementations trasse runs, and do their IEEE
 * double operations in a fixed order (built with -ffp-contract=off: no fused multiply-add may
 * change a bit): the profile fit as matcher/online/profilefit.py's numpy loop does for other
 * grids (to 1e-9: that one sums pairwise), the odometry run as the live engine's
 * OnlineMatcher._odometry and tests/oracles/kernels.py (to the bit).
 *
 * 1. The profile fit's Gauss-Newton loop on a uniform reference grid (dissertation
 *    6.1.2): matcher/online/profilefit.py, _fit_compiled.
 *
 * gauss_newton(x, f1, g0, step, row_ok, grid, c0, c1, c2, c3, params, free_amplitude,
 *              free_scale, scale_sigma, scale_prior, max_iterations, tolerance, min_points,
 *              inverse, residuals) -> (status, iterations, converged, vv, used)
 *
 * Arrays are C-contiguous float64 (row_ok: uint8/bool); params [a, b, m, u] is updated in
 * place; inverse (16 doubles) receives N^-1 in the free parameters' rows and columns, zero
 * elsewhere; residuals[:used] receives v of the last iteration. scale_sigma NaN: no prior.
 * Status: 0 ok, 1 too few samples on the reference, 2 singular, 3 diverged.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#include "../../vehicle/_buffers.h"

enum { OK = 0, TOO_FEW = 1, SINGULAR = 2, DIVERGED = 3 };

/* ----------------------------------------------------------------- 1. Gauss-Newton */

/* Lower Cholesky factor of a[:k][:k] in place; 0 when not positive definite. */
static int cholesky(double a[4][4], int k)
{
    for (int i = 0; i < k; i++) {
        for (int j = 0; j <= i; j++) {
            double acc = a[i][j];
            for (int q = 0; q < j; q++)
                acc -= a[i][q] * a[j][q];
            if (i == j) {
                if (!(acc > 0.0)) /* also NaN */
                    return 0;
                a[i][i] = sqrt(acc);
            } else {
                a[i][j] = acc / a[j][j];
            }
        }
    }
    return 1;
}

/* rhs <- x with L L^T x = rhs (forward, then backward substitution). */
static void solve(double low[4][4], double rhs[4], int k)
{
    for (int i = 0; i < k; i++) {
        double acc = rhs[i];
        for (int q = 0; q < i; q++)
            acc -= low[i][q] * rhs[q];
        rhs[i] = acc / low[i][i];
    }
    for (int i = k - 1; i >= 0; i--) {
        double acc = rhs[i];
        for (int q = i + 1; q < k; q++)
            acc -= low[q][i] * rhs[q];
        rhs[i] = acc / low[i][i];
    }
}

/* 2^52: from there on every double is an integer */
#define TWO52 4503599627370496.0

/* *j = nearbyint(v) when that lies in 0..last (as ``pos >= 0 && pos <= last`` tests the
 * rounded value), else 0 (also for NaN). Without the library call, to the bit: for
 * 0 <= v < 2^52, v + 2^52 rounds v to the nearest integer, half to even (2^52 is even),
 * and subtracting 2^52 is exact; a v in [-0.5, 0) rounds to -0, row 0; from 2^52 on v is
 * an integer already. (The compiler may not fold (v + c) - c: no -ffast-math.) */
static inline int nearest_row(double v, double last, Py_ssize_t *j)
{
    if (!(v >= -0.5))
        return 0;
    double pos = v < 0.0 ? 0.0 : v < TWO52 ? (v + TWO52) - TWO52 : v;
    if (!(pos <= last))
        return 0;
    *j = (Py_ssize_t)pos;
    return 1;
}

/* A uniform reference as the fit reads it: origin, step, last row, usable rows, grid and the
 * cubics' coefficients. */
typedef struct {
    double g0, step, last;
    const unsigned char *row_ok;
    const double *grid, *c0, *c1, *c2, *c3;
} reference;

/* The reference's value *f2 and slope *d2 at y (the nearest row's cubic in Horner form);
 * 0 when the sample drops out: off the grid, a row without a polynomial, or f1 not finite. */
static inline int reference_at(const reference *r, double y, double f1, double *f2,
                               double *d2)
{
    Py_ssize_t j;
    if (!nearest_row((y - r->g0) / r->step, r->last, &j))
        return 0;
    if (!r->row_ok[j] || !isfinite(f1))
        return 0;
    double d = y - r->grid[j];
    *f2 = ((r->c3[j] * d + r->c2[j]) * d + r->c1[j]) * d + r->c0[j];
    *d2 = (3.0 * r->c3[j] * d + 2.0 * r->c2[j]) * d + r->c1[j];
    return 1;
}

static PyObject *gauss_newton(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *ox, *of1, *orow, *ogrid, *oc0, *oc1, *oc2, *oc3, *oparams, *oinv, *ores;
    double g0, step, scale_sigma, scale_prior, tolerance;
    int free_amplitude, free_scale, max_iterations, min_points;
    if (!PyArg_ParseTuple(args, "OOddOOOOOOOppddidiOO", &ox, &of1, &g0, &step, &orow, &ogrid,
                          &oc0, &oc1, &oc2, &oc3, &oparams, &free_amplitude, &free_scale,
                          &scale_sigma, &scale_prior, &max_iterations, &tolerance,
                          &min_points, &oinv, &ores))
        return NULL;
    Py_buffer bx, bf1, brow, bgrid, bc0, bc1, bc2, bc3, bparams, binv, bres;
    Py_buffer *all[] = {&bx, &bf1, &brow, &bgrid, &bc0, &bc1, &bc2, &bc3, &bparams, &binv, &bres};
    int got = 0;
    PyObject *result = NULL;
    if (!get_doubles(ox, &bx, -1, 0, "x")) goto done;
    got++;
    Py_ssize_t n = bx.len / 8;
    if (!get_doubles(of1, &bf1, n, 0, "f1")) goto done;
    got++;
    if (PyObject_GetBuffer(orow, &brow, PyBUF_C_CONTIGUOUS) < 0) goto done;
    got++;
    Py_ssize_t size = brow.len; /* one byte per grid row */
    if (!get_doubles(ogrid, &bgrid, size, 0, "grid")) goto done;
    got++;
    if (!get_doubles(oc0, &bc0, size, 0, "c0")) goto done;
    got++;
    if (!get_doubles(oc1, &bc1, size, 0, "c1")) goto done;
    got++;
    if (!get_doubles(oc2, &bc2, size, 0, "c2")) goto done;
    got++;
    if (!get_doubles(oc3, &bc3, size, 0, "c3")) goto done;
    got++;
    if (!get_doubles(oparams, &bparams, 4, 1, "params")) goto done;
    got++;
    if (!get_doubles(oinv, &binv, 16, 1, "inverse")) goto done;
    got++;
    if (!get_doubles(ores, &bres, n, 1, "residuals")) goto done;
    got++;

    const double *x = bx.buf, *f1 = bf1.buf, *grid = bgrid.buf;
    const double *c0 = bc0.buf, *c1 = bc1.buf, *c2 = bc2.buf, *c3 = bc3.buf;
    const unsigned char *row_ok = brow.buf;
    double *params = bparams.buf, *inverse = binv.buf, *residuals = bres.buf;
    const Py_ssize_t last = size - 1;
    int which[4], k = 0;
    const int free_[4] = {free_amplitude, 1, free_scale, 1};
    for (int i = 0; i < 4; i++)
        if (free_[i])
            which[k++] = i;
    const int k_scale = free_amplitude ? 2 : 1; /* row of m among the free parameters */
    double a = params[0], b = params[1], m = params[2], u = params[3];
    double normal[4][4], rhs[4], col[4], delta[4];
    double vv = 0.0, w2 = 0.0;
    Py_ssize_t used = 0;
    int converged = 0, it = 0, status = OK;
    const reference ref = {g0, step, (double)last, row_ok, grid, c0, c1, c2, c3};
    for (it = 1; it <= max_iterations; it++) {
        memset(normal, 0, sizeof normal);
        memset(rhs, 0, sizeof rhs);
        vv = 0.0;
        used = 0;
        if (k == 4) {
            /* all four free (the engine's fits): the loop below with its sums in
             * registers, each sum taking the same terms in the same order */
            double n00 = 0.0, n10 = 0.0, n11 = 0.0, n20 = 0.0, n21 = 0.0, n22 = 0.0;
            double n30 = 0.0, n31 = 0.0, n32 = 0.0, n33 = 0.0;
            double r0 = 0.0, r1 = 0.0, r2 = 0.0, r3 = 0.0, sv = 0.0;
            for (Py_ssize_t i = 0; i < n; i++) {
                double y = m * x[i] - u, f2, d2;
                if (!reference_at(&ref, y, f1[i], &f2, &d2))
                    continue;
                double k0 = f2, k1 = 1.0, k2 = a * d2 * x[i], k3 = -a * d2;
                double v = f1[i] - (a * f2 + b);
                residuals[used++] = v;
                sv += v * v;
                r0 += k0 * v;
                n00 += k0 * k0;
                r1 += k1 * v;
                n10 += k1 * k0;
                n11 += k1 * k1;
                r2 += k2 * v;
                n20 += k2 * k0;
                n21 += k2 * k1;
                n22 += k2 * k2;
                r3 += k3 * v;
                n30 += k3 * k0;
                n31 += k3 * k1;
                n32 += k3 * k2;
                n33 += k3 * k3;
            }
            vv = sv;
            rhs[0] = r0;
            rhs[1] = r1;
            rhs[2] = r2;
            rhs[3] = r3;
            normal[0][0] = n00;
            normal[1][0] = n10;
            normal[1][1] = n11;
            normal[2][0] = n20;
            normal[2][1] = n21;
            normal[2][2] = n22;
            normal[3][0] = n30;
            normal[3][1] = n31;
            normal[3][2] = n32;
            normal[3][3] = n33;
        } else {
            for (Py_ssize_t i = 0; i < n; i++) {
                double y = m * x[i] - u, f2, d2;
                if (!reference_at(&ref, y, f1[i], &f2, &d2))
                    continue;
                col[0] = f2;
                col[1] = 1.0;
                col[2] = a * d2 * x[i];
                col[3] = -a * d2;
                double v = f1[i] - (a * f2 + b);
                residuals[used++] = v;
                vv += v * v;
                for (int p = 0; p < k; p++) {
                    double cp = col[which[p]];
                    rhs[p] += cp * v;
                    for (int q = 0; q <= p; q++)
                        normal[p][q] += cp * col[which[q]];
                }
            }
        }
        if (used < min_points) {
            status = TOO_FEW;
            break;
        }
        if (free_scale && !isnan(scale_sigma)) {
            /* the prior row w dm = w (m_prior - m), sigma0 frozen after two iterations */
            if (it <= 2) {
                double s0 = vv / (double)(used - 4 > 1 ? used - 4 : 1);
                w2 = (s0 > 1e-12 ? s0 : 1e-12) / (scale_sigma * scale_sigma);
            }
            normal[k_scale][k_scale] += w2;
            rhs[k_scale] += w2 * (scale_prior - m);
        }
        if (!cholesky(normal, k)) {
            status = SINGULAR;
            break;
        }
        solve(normal, rhs, k);
        memset(delta, 0, sizeof delta);
        for (int p = 0; p < k; p++)
            delta[which[p]] = rhs[p];
        a += delta[0];
        b += delta[1];
        m += delta[2];
        u += delta[3];
        params[0] = a;
        params[1] = b;
        params[2] = m;
        params[3] = u;
        if (!(isfinite(a) && isfinite(b) && isfinite(m) && isfinite(u))) {
            status = DIVERGED;
            break;
        }
        if (fabs(delta[3]) < tolerance && fabs(delta[2]) < tolerance * 0.1) {
            converged = 1;
            break;
        }
    }
    if (it > max_iterations)
        it = max_iterations;
    if (status == OK) { /* N^-1 from the last factor, column by column */
        memset(inverse, 0, 16 * sizeof(double));
        for (int c = 0; c < k; c++) {
            double unit[4] = {0.0, 0.0, 0.0, 0.0};
            unit[c] = 1.0;
            solve(normal, unit, k);
            for (int r = 0; r < k; r++)
                inverse[4 * which[r] + which[c]] = unit[r];
        }
    }
    result = Py_BuildValue("iiOdn", status, it, converged ? Py_True : Py_False, vv, used);
done:
    for (int i = 0; i < got; i++)
        PyBuffer_Release(all[i]);
    return result;
}


/* ----------------------------------------------------------------- 2. odometry run */

/*
 * The file path's per-step odometry (matcher/online/odometry_steps.py run): the same
 * operations in the same order as OnlineMatcher._odometry, the live path:
 *
 * odometry_loop(t_ns, ds_m, dphi_rad, dt_s, yaw_rate, yaw_t, lo, hi, own_rate, own_t,
 *               scale, offset, half, dr_epoch, s_epoch, epochs, state, settle_s, min_still_s,
 *               max_still_rate)
 *   -> (end, epoch, state, dphi_drs, s_after, samples)
 *
 * The columns are lists (t_ns, yaw_t: int or None; the others float, yaw_rate None where
 * yaw_t is); state = (s_meas, phi_gyro, phi_wheel, still_s, bias_num, bias_den, next_sample)
 * in and out; dphi_drs and s_after have one float per step taken, samples one
 * (s, t_s, phi_gyro, phi_wheel) tuple per window sample; end is the next step, epoch whether
 * steps[end - 1] made a dead-reckoning epoch.
 */
static PyObject *odometry_loop(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *lt, *lds, *ldphi, *ldt, *lrate, *lyawt, *oown_rate, *oown_t;
    Py_ssize_t lo, hi;
    double scale, offset, half, dr_epoch, s_epoch, settle_s, min_still_s, max_still_rate;
    int epochs;
    double s_meas, phi_gyro, phi_wheel, still, num, den, nxt;
    if (!PyArg_ParseTuple(args, "O!O!O!O!O!O!nnOOdddddp(ddddddd)ddd", &PyList_Type, &lt,
                          &PyList_Type, &lds, &PyList_Type, &ldphi, &PyList_Type, &ldt,
                          &PyList_Type, &lrate, &PyList_Type, &lyawt, &lo, &hi, &oown_rate,
                          &oown_t, &scale, &offset, &half, &dr_epoch, &s_epoch, &epochs,
                          &s_meas, &phi_gyro, &phi_wheel, &still, &num, &den, &nxt,
                          &settle_s, &min_still_s, &max_still_rate))
        return NULL;
    Py_ssize_t size = PyList_GET_SIZE(lt);
    if (lo < 0 || hi > size || lo > hi || PyList_GET_SIZE(lds) < hi ||
        PyList_GET_SIZE(ldphi) < hi || PyList_GET_SIZE(ldt) < hi ||
        PyList_GET_SIZE(lrate) < hi || PyList_GET_SIZE(lyawt) < hi) {
        PyErr_SetString(PyExc_IndexError, "odometry_loop: rows lo:hi outside the columns");
        return NULL;
    }
    double own_rate = 0.0;
    int own_known = oown_t != Py_None;
    long long own_t = 0;
    if (own_known) {
        own_t = PyLong_AsLongLong(oown_t);
        if (own_t == -1 && PyErr_Occurred())
            return NULL;
        if (!as_double(oown_rate, &own_rate))
            return NULL;
    }
    PyObject *dphi_drs = PyList_New(0), *s_after = PyList_New(0), *samples = PyList_New(0);
    if (!dphi_drs || !s_after || !samples)
        goto fail;
    int have_bias = den >= min_still_s;
    double bias = have_bias ? num / den : 0.0;
    Py_ssize_t end = hi;
    int epoch = 0;
    for (Py_ssize_t k = lo; k < hi; k++) {
        long long t = PyLong_AsLongLong(PyList_GET_ITEM(lt, k));
        if (t == -1 && PyErr_Occurred())
            goto fail;
        double d, dt, dphi_wheel, rate = 0.0;
        if (!as_double(PyList_GET_ITEM(lds, k), &d) || !as_double(PyList_GET_ITEM(ldt, k), &dt) ||
            !as_double(PyList_GET_ITEM(ldphi, k), &dphi_wheel))
            goto fail;
        PyObject *oyaw_t = PyList_GET_ITEM(lyawt, k);
        int known;
        long long yaw_t = 0;
        if (oyaw_t == Py_None) {
            known = own_known;
            yaw_t = own_t;
            rate = own_rate;
        } else {
            known = 1;
            yaw_t = PyLong_AsLongLong(oyaw_t);
            if ((yaw_t == -1 && PyErr_Occurred()) || !as_double(PyList_GET_ITEM(lrate, k), &rate))
                goto fail;
        }
        int fresh = known && t - yaw_t < 200000000LL;
        double dphi_gyro = fresh ? rate * dt : dphi_wheel;
        if (d == 0.0) {
            if (fresh && still >= settle_s
                && (den <= 0.0 || fabs(dphi_gyro - num / den * dt) <= max_still_rate * dt)) {
                /* ZUPT (8.2.3), see _odometry */
                num += dphi_gyro;
                den += dt;
                have_bias = den >= min_still_s;
                bias = have_bias ? num / den : 0.0;
            }
            still += dt;
        } else {
            still = 0.0;
        }
        phi_gyro += dphi_gyro;
        phi_wheel += dphi_wheel;
        double dphi_dr = have_bias && fresh ? dphi_gyro - bias * dt : dphi_gyro;
        PyObject *item = PyFloat_FromDouble(dphi_dr);
        if (!item || PyList_Append(dphi_drs, item) < 0) {
            Py_XDECREF(item);
            goto fail;
        }
        Py_DECREF(item);
        double ds = d * scale;
        if (offset != 0.0 && (ds > 0.01 || ds < -0.01)) { /* NaN offset counts, as in Python */
            double f = 1.0 + offset * (dphi_dr / ds);
            ds /= f < 0.5 ? 0.5 : f > 1.5 ? 1.5 : f;
        }
        s_meas += fabs(ds);
        item = PyFloat_FromDouble(s_meas);
        if (!item || PyList_Append(s_after, item) < 0) {
            Py_XDECREF(item);
            goto fail;
        }
        Py_DECREF(item);
        if (s_meas >= nxt) {
            PyObject *row = Py_BuildValue("(dddd)", s_meas, (double)t * 1e-9, phi_gyro,
                                          phi_wheel);
            if (!row || PyList_Append(samples, row) < 0) {
                Py_XDECREF(row);
                goto fail;
            }
            Py_DECREF(row);
            nxt = s_meas + half;
        }
        if (epochs && s_meas - s_epoch >= dr_epoch) {
            end = k + 1;
            epoch = 1;
            break;
        }
    }
    return Py_BuildValue("nO(ddddddd)NNN", end, epoch ? Py_True : Py_False, s_meas, phi_gyro,
                         phi_wheel, still, num, den, nxt, dphi_drs, s_after, samples);
fail:
    Py_XDECREF(dphi_drs);
    Py_XDECREF(s_after);
    Py_XDECREF(samples);
    return NULL;
}

/* --------------------------------------------------------- 3. local cubic evaluation */

/*
 * A local cubic fit on a uniform grid evaluated at many arclengths (dissertation 6.1: from
 * the stored coefficients of the nearest grid point): matcher/localfit.py,
 * LocalCubicFit.value / derivative / second_derivative.
 *
 * local_cubic_eval(coeffs, grid, step, s, out, which) -> None
 *
 * coeffs (n x 4, row-major), grid (n), s and out (m) C-contiguous float64; which 0: value,
 * 1: first, 2: second derivative. Per s: j = rint((s - grid[0]) / step), NaN outside
 * 0..n-1 (and for NaN s), else the polynomial of row j at d = s - grid[j] in Horner form,
 * the operations of localfit.py's numpy expressions in their order (tests/oracles/kernels.py
 * holds those expressions; the tests compare to the bit).
 */

static PyObject *local_cubic_eval(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *oc, *ogrid, *os, *oout;
    double step;
    int which;
    if (!PyArg_ParseTuple(args, "OOdOOi", &oc, &ogrid, &step, &os, &oout, &which))
        return NULL;
    if (which < 0 || which > 2 || !(step > 0)) {
        PyErr_SetString(PyExc_ValueError, "which: 0, 1 or 2; step: positive");
        return NULL;
    }
    Py_buffer views[4];
    array_arg grid_arg[1] = {{ogrid, "grid", 0, 0}};
    if (!get_arrays(grid_arg, views, 1, -1))
        return NULL;
    Py_ssize_t n = views[0].len / 8;
    array_arg rest[3] = {{oc, "coeffs", 0, 0}, {os, "s", 0, 0}, {oout, "out", 1, 0}};
    if (!get_doubles(rest[0].obj, &views[1], 4 * n, 0, "coeffs")) {
        release_arrays(views, 1);
        return NULL;
    }
    if (!get_arrays(rest + 1, views + 2, 2, -1)) {
        release_arrays(views, 2);
        return NULL;
    }
    if (views[3].len != views[2].len) {
        release_arrays(views, 4);
        PyErr_SetString(PyExc_TypeError, "out: as long as s");
        return NULL;
    }
    const double *grid = views[0].buf, *c = views[1].buf, *s = views[2].buf;
    double *out = views[3].buf;
    const Py_ssize_t m = views[2].len / 8;
    const double g0 = n ? grid[0] : 0.0, top = (double)(n - 1);
    for (Py_ssize_t k = 0; k < m; k++) {
        Py_ssize_t j;
        if (!nearest_row((s[k] - g0) / step, top, &j)) { /* outside, or NaN */
            out[k] = NAN;
            continue;
        }
        const double *r = c + 4 * j;
        double d = s[k] - grid[j];
        if (which == 0)
            out[k] = ((r[3] * d + r[2]) * d + r[1]) * d + r[0];
        else if (which == 1)
            out[k] = (3.0 * r[3] * d + 2.0 * r[2]) * d + r[1];
        else
            out[k] = 6.0 * r[3] * d + 2.0 * r[2];
    }
    release_arrays(views, 4);
    Py_RETURN_NONE;
}

/*
 * Whether a profile meets a uniform local cubic fit anywhere: matcher/online/profilefit.py,
 * meets (the engine asks it of every hypothesis before its warm-started fit).
 *
 * profile_meets(x, shift, g0, step, row_ok) -> bool
 *
 * True when for some x[i] the nearest grid row of y = shift + x[i], j = rint((y - g0) /
 * step), lies in 0..len(row_ok)-1 with row_ok[j] set: overlaps(reference, shift + x) of
 * profilefit.py, its numpy expressions a sample at a time.
 */

static PyObject *profile_meets(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *ox, *orow;
    double shift, g0, step;
    if (!PyArg_ParseTuple(args, "OdddO", &ox, &shift, &g0, &step, &orow))
        return NULL;
    Py_buffer bx, brow;
    if (!get_doubles(ox, &bx, -1, 0, "x"))
        return NULL;
    if (PyObject_GetBuffer(orow, &brow, PyBUF_C_CONTIGUOUS) < 0) {
        PyBuffer_Release(&bx);
        return NULL;
    }
    const double *x = bx.buf;
    const unsigned char *row_ok = brow.buf;
    const Py_ssize_t n = bx.len / 8;
    const double last = (double)(brow.len - 1);
    int hit = 0;
    for (Py_ssize_t i = 0; i < n && !hit; i++) {
        Py_ssize_t j;
        if (nearest_row((shift + x[i] - g0) / step, last, &j) && row_ok[j])
            hit = 1;
    }
    PyBuffer_Release(&brow);
    PyBuffer_Release(&bx);
    return PyBool_FromLong(hit);
}

/* ------------------------------------------------- 4. projection onto a route's links */

/*
 * The nearest point of a route's consecutive edges to a fix, between two route arclengths:
 * matcher/online/alternatives.py, project_on_links (run for every alternative at every fix;
 * Python's per-operation cost there was a tenth of a GNSS-only epoch).
 *
 * project_links(segments, links, px, py, s_lo, s_hi) -> (s, distance, heading) | None
 *
 * segments: dict edge -> list of (offset, length, length^2, x, y, dx, dy, heading) tuples
 * (EdgeGeometryCache.segments); links: sequence of objects with edge, start_s and length
 * (RouteLink). None when an edge's segments are not in the dict yet or no segment lies in
 * s_lo..s_hi: the caller's Python loop then does it (and fills the dict). The operations are
 * the Python loop's, in its order (to the bit: tests/online/test_kubicka.py).
 */

static PyObject *str_edge, *str_start_s, *str_length;

static int attr_double(PyObject *obj, PyObject *name, double *out)
{
    PyObject *v = PyObject_GetAttr(obj, name);
    if (!v)
        return 0;
    *out = PyFloat_AsDouble(v);
    Py_DECREF(v);
    return !(*out == -1.0 && PyErr_Occurred());
}

/*
 * One link's sides (a list of the 8-tuples above, its route arclength at ``base``) against
 * the point, within s_lo..s_hi: the nearest so far in *best_d2, *best_s, *best_h (the
 * Python loop's operations, in its order). 0 on an error.
 */
static int project_sides(PyObject *segs, double base, double px, double py, double s_lo,
                         double s_hi, double *best_d2, double *best_s, double *best_h)
{
    if (!PyList_Check(segs)) {
        PyErr_SetString(PyExc_TypeError, "segments: a list of tuples per edge");
        return 0;
    }
    const Py_ssize_t m = PyList_GET_SIZE(segs);
    for (Py_ssize_t k = 0; k < m; k++) {
        PyObject *row = PyList_GET_ITEM(segs, k);
        if (!PyTuple_Check(row) || PyTuple_GET_SIZE(row) != 8) {
            PyErr_SetString(PyExc_TypeError, "segments: 8-tuples");
            return 0;
        }
        double v[8];
        for (int q = 0; q < 8; q++) {
            v[q] = PyFloat_AsDouble(PyTuple_GET_ITEM(row, q));
            if (v[q] == -1.0 && PyErr_Occurred())
                return 0;
        }
        const double o0 = v[0], seg = v[1], seg2 = v[2], ax = v[3], ay = v[4], dx = v[5],
                     dy = v[6], heading = v[7];
        const double s0 = base + o0;
        if (s0 + seg < s_lo || s0 > s_hi)
            continue;
        double t = ((px - ax) * dx + (py - ay) * dy) / seg2;
        const double lo = (s_lo - s0) / seg;
        const double hi = (s_hi - s0) / seg;
        if (t < lo)
            t = lo;
        if (t < 0.0)
            t = 0.0;
        if (t > hi)
            t = hi;
        if (t > 1.0)
            t = 1.0;
        const double qx = ax + t * dx - px, qy = ay + t * dy - py;
        const double d2 = qx * qx + qy * qy;
        if (d2 < *best_d2) {
            *best_d2 = d2;
            *best_s = s0 + t * seg;
            *best_h = heading;
        }
    }
    return 1;
}

static PyObject *project_links(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *known, *olinks;
    double px, py, s_lo, s_hi;
    if (!PyArg_ParseTuple(args, "O!Odddd", &PyDict_Type, &known, &olinks, &px, &py, &s_lo,
                          &s_hi))
        return NULL;
    if (!str_edge && !((str_edge = PyUnicode_InternFromString("edge"))
                       && (str_start_s = PyUnicode_InternFromString("start_s"))
                       && (str_length = PyUnicode_InternFromString("length"))))
        return NULL;
    PyObject *links = PySequence_Fast(olinks, "links: a sequence");
    if (!links)
        return NULL;
    double best_d2 = INFINITY, best_s = 0.0, best_h = 0.0;
    const Py_ssize_t n = PySequence_Fast_GET_SIZE(links);
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *link = PySequence_Fast_GET_ITEM(links, i);
        double base, length;
        if (!attr_double(link, str_start_s, &base) || !attr_double(link, str_length, &length))
            goto fail;
        if (base + length < s_lo || base > s_hi)
            continue;
        PyObject *edge = PyObject_GetAttr(link, str_edge);
        if (!edge)
            goto fail;
        PyObject *segs = PyDict_GetItemWithError(known, edge); /* borrowed */
        Py_DECREF(edge);
        if (!segs) {
            if (PyErr_Occurred())
                goto fail;
            Py_DECREF(links);
            Py_RETURN_NONE; /* not cached yet: the Python loop */
        }
        if (!project_sides(segs, base, px, py, s_lo, s_hi, &best_d2, &best_s, &best_h))
            goto fail;
    }
    Py_DECREF(links);
    if (best_d2 == INFINITY)
        Py_RETURN_NONE; /* nothing in range: the Python loop's fallback */
    return Py_BuildValue("(ddd)", best_s, sqrt(best_d2), best_h);
fail:
    Py_DECREF(links);
    return NULL;
}

/* ---------------------------------- 5. GNSS-only matching of the route alternatives */

/*
 * GNSS only, the fix against each route alternative as one more residual of its window
 * (dissertation §8.4.3, the coordinate method): matcher/online/alternatives.py,
 * match_gnss_only (every alternative at every full epoch, the single one at a light epoch;
 * in Python this loop was a third of a GNSS-only drive's matching time). The operations are
 * those of tests/oracles/gnss_match.py, in its order (to the bit: tests/online/
 * test_gnss_match_oracle.py).
 *
 * gnss_match(segments, points, alts, start, fix, evidence, hard2, lost) -> int | (int, edge)
 *
 * segments: EdgeGeometryCache._segments (see 4.); points: EdgeGeometryCache._cache, dict
 * edge -> (xs, ys, offsets) lists; alts: a list of Alternative; fix: the tuple (gx, gy, d,
 * disp or None, disp_len, s_meas, window_m, transition_weight, displacement_weight,
 * fit_gate_m). Each alternative from ``start`` on: the route between max(s + d - margin, s)
 * and s + d + margin (margin = max(15, 0.6 d + 8)) projected on, r² = distance² +
 * transition_weight (s_new - s - d)² + displacement_weight |disp - disp_len (cos, sin)
 * heading|², then evidence_m += d (when ``evidence`` is true), fit_offset = None, s = s_new, fitted_s = s_new where
 * distance <= fit_gate_m, and (s_meas, r²) into the residual window (Alternative.add_residual).
 * With hard2 finite (one alternative, the light epoch): nothing changes and the result is -1
 * when r² > hard2 or the window's σ0 after it would exceed ``lost``. The result is the number
 * of alternatives done (len(alts)), or (index, edge) where an edge's geometry is not cached:
 * the caller caches it and calls again from that index (nothing of that one has changed).
 */

static PyObject *str_s, *str_link, *str_parent, *str_fit_offset, *str_fitted_s,
    *str_residuals, *str_sum_r2, *str_sigma0, *str_evidence_m, *str_append, *str_popleft,
    *math_hypot;

static int gnss_names(void)
{
    if (str_s)
        return 1;
    if (!str_edge && !((str_edge = PyUnicode_InternFromString("edge"))
                       && (str_start_s = PyUnicode_InternFromString("start_s"))
                       && (str_length = PyUnicode_InternFromString("length"))))
        return 0;
    PyObject *math = PyImport_ImportModule("math");
    if (!math)
        return 0;
    math_hypot = PyObject_GetAttrString(math, "hypot");
    Py_DECREF(math);
    if (!math_hypot)
        return 0;
    return (str_link = PyUnicode_InternFromString("link"))
        && (str_parent = PyUnicode_InternFromString("parent"))
        && (str_fit_offset = PyUnicode_InternFromString("fit_offset"))
        && (str_fitted_s = PyUnicode_InternFromString("fitted_s"))
        && (str_residuals = PyUnicode_InternFromString("residuals"))
        && (str_sum_r2 = PyUnicode_InternFromString("_sum_r2"))
        && (str_sigma0 = PyUnicode_InternFromString("sigma0"))
        && (str_evidence_m = PyUnicode_InternFromString("evidence_m"))
        && (str_append = PyUnicode_InternFromString("append"))
        && (str_popleft = PyUnicode_InternFromString("popleft"))
        && (str_s = PyUnicode_InternFromString("s"));
}

static int set_double(PyObject *obj, PyObject *name, double value)
{
    PyObject *v = PyFloat_FromDouble(value);
    if (!v)
        return 0;
    const int rc = PyObject_SetAttr(obj, name, v);
    Py_DECREF(v);
    return rc == 0;
}

/* Python's math.hypot (its own correctly rounded algorithm, not libm's), to the bit. */
static int py_hypot(double a, double b, double *out)
{
    PyObject *pa = PyFloat_FromDouble(a), *pb = PyFloat_FromDouble(b);
    PyObject *r = NULL;
    if (pa && pb) {
        PyObject *argv[2] = {pa, pb};
        r = PyObject_Vectorcall(math_hypot, argv, 2, NULL);
    }
    Py_XDECREF(pa);
    Py_XDECREF(pb);
    if (!r)
        return 0;
    *out = PyFloat_AsDouble(r);
    Py_DECREF(r);
    return 1;
}

static int list_double(PyObject *list, Py_ssize_t k, double *out)
{
    *out = PyFloat_AsDouble(PyList_GET_ITEM(list, k));
    return !(*out == -1.0 && PyErr_Occurred());
}

/* EdgeGeometryCache.position from its (xs, ys, offsets) lists: 1, 0 on an error. */
static int edge_position(PyObject *pts, double offset, double *x, double *y, double *h)
{
    if (!PyTuple_Check(pts) || PyTuple_GET_SIZE(pts) != 3) {
        PyErr_SetString(PyExc_TypeError, "points: (xs, ys, offsets) per edge");
        return 0;
    }
    PyObject *xs = PyTuple_GET_ITEM(pts, 0), *ys = PyTuple_GET_ITEM(pts, 1),
             *oo = PyTuple_GET_ITEM(pts, 2);
    if (!PyList_Check(xs) || !PyList_Check(ys) || !PyList_Check(oo) ||
        PyList_GET_SIZE(oo) < 2 || PyList_GET_SIZE(xs) != PyList_GET_SIZE(oo) ||
        PyList_GET_SIZE(ys) != PyList_GET_SIZE(oo)) {
        PyErr_SetString(PyExc_TypeError, "points: lists of at least two points");
        return 0;
    }
    const Py_ssize_t n = PyList_GET_SIZE(oo);
    double last, a, b, x0, x1, y0, y1;
    if (!list_double(oo, n - 1, &last))
        return 0;
    if (0.0 > offset) /* min(max(offset, 0.0), last) */
        offset = 0.0;
    if (last < offset)
        offset = last;
    Py_ssize_t k = 0;
    for (;;) {
        if (!list_double(oo, k + 1, &b))
            return 0;
        if (!(k < n - 2 && b < offset))
            break;
        k++;
    }
    if (!list_double(oo, k, &a) || !list_double(xs, k, &x0) || !list_double(xs, k + 1, &x1)
        || !list_double(ys, k, &y0) || !list_double(ys, k + 1, &y1))
        return 0;
    const double length = b - a;
    const double t = length > 0 ? (offset - a) / length : 0.0;
    const double dx = x1 - x0, dy = y1 - y0;
    *x = x0 + t * dx;
    *y = y0 + t * dy;
    *h = atan2(dy, dx);
    return 1;
}

typedef struct {
    double gx, gy, d, dispx, dispy, disp_len, s_meas, window, weight, dweight, fit_gate;
    int has_disp;
} GnssFixArgs;

typedef struct {
    PyObject *edge; /* a new reference */
    double start_s, length;
} LinkRow;

enum { MATCH_ERROR = 0, MATCH_OK = 1, MATCH_MISSING = 2 };

/*
 * The projection of one alternative (Alternative.tail_edges, then project_on_links with its
 * fallback): s_new, distance, heading; MATCH_MISSING with *missing (a new reference) when an
 * edge's geometry is not cached.
 */
static int gnss_project(PyObject *segs_known, PyObject *pts_known, PyObject *alt,
                        const GnssFixArgs *f, double alt_s, double *s_new, double *dist,
                        double *heading, PyObject **missing)
{
    const double m0 = 0.6 * f->d + 8.0;
    const double margin = m0 > 15.0 ? m0 : 15.0; /* max(15.0, 0.6 * d + 8.0) */
    const double centre = alt_s + f->d;
    const double s_from = centre - margin - 1.0;
    double s_lo = centre - margin;
    if (alt_s > s_lo) /* max(centre - margin, alt.s) */
        s_lo = alt_s;
    const double s_hi = centre + margin;
    LinkRow stack[64], *rows = stack;
    Py_ssize_t n = 0, cap = 64;
    int status = MATCH_ERROR;
    PyObject *link = PyObject_GetAttr(alt, str_link);
    if (!link)
        return MATCH_ERROR;
    while (link != Py_None) { /* tail_edges(centre - margin - 1.0), last link first */
        if (n == cap) {
            LinkRow *grown = PyMem_Malloc(2 * cap * sizeof(LinkRow));
            if (!grown) {
                PyErr_NoMemory();
                Py_DECREF(link);
                goto done;
            }
            memcpy(grown, rows, n * sizeof(LinkRow));
            if (rows != stack)
                PyMem_Free(rows);
            rows = grown;
            cap *= 2;
        }
        LinkRow *row = &rows[n];
        if (!attr_double(link, str_start_s, &row->start_s)
            || !attr_double(link, str_length, &row->length)
            || !(row->edge = PyObject_GetAttr(link, str_edge))) {
            Py_DECREF(link);
            goto done;
        }
        n++;
        if (row->start_s <= s_from) {
            Py_DECREF(link);
            break;
        }
        PyObject *parent = PyObject_GetAttr(link, str_parent);
        Py_DECREF(link);
        if (!parent)
            goto done;
        link = parent;
    }
    if (link == Py_None)
        Py_DECREF(link);
    if (n == 0) {
        PyErr_SetString(PyExc_ValueError, "an alternative without a link");
        goto done;
    }
    double best_d2 = INFINITY, best_s = 0.0, best_h = 0.0;
    for (Py_ssize_t i = n - 1; i >= 0; i--) { /* driving order */
        const double base = rows[i].start_s;
        if (base + rows[i].length < s_lo || base > s_hi)
            continue;
        PyObject *segs = PyDict_GetItemWithError(segs_known, rows[i].edge); /* borrowed */
        if (!segs) {
            if (PyErr_Occurred())
                goto done;
            Py_INCREF(rows[i].edge);
            *missing = rows[i].edge;
            status = MATCH_MISSING;
            goto done;
        }
        if (!project_sides(segs, base, f->gx, f->gy, s_lo, s_hi, &best_d2, &best_s, &best_h))
            goto done;
    }
    if (best_d2 == INFINITY) { /* nothing in range: the nearest end of the known route */
        const LinkRow *use = rows[0].start_s <= s_lo ? &rows[0] : &rows[n - 1];
        double s = use->start_s > s_lo ? use->start_s : s_lo;
        const double end_s = use->start_s + use->length;
        if (end_s < s)
            s = end_s;
        PyObject *pts = PyDict_GetItemWithError(pts_known, use->edge); /* borrowed */
        if (!pts) {
            if (PyErr_Occurred())
                goto done;
            Py_INCREF(use->edge);
            *missing = use->edge;
            status = MATCH_MISSING;
            goto done;
        }
        double x, y, h;
        if (!edge_position(pts, s - use->start_s, &x, &y, &h) ||
            !py_hypot(x - f->gx, y - f->gy, dist))
            goto done;
        *s_new = s;
        *heading = h;
    } else {
        *s_new = best_s;
        *dist = sqrt(best_d2);
        *heading = best_h;
    }
    status = MATCH_OK;
done:
    for (Py_ssize_t i = 0; i < n; i++)
        Py_DECREF(rows[i].edge);
    if (rows != stack)
        PyMem_Free(rows);
    return status;
}

/* (s_meas, r2) into the residual window (Alternative.add_residual). */
static int add_residual(PyObject *alt, double s_meas, double r2, double window)
{
    double total;
    PyObject *res = PyObject_GetAttr(alt, str_residuals);
    if (!res)
        return 0;
    PyObject *item = Py_BuildValue("(dd)", s_meas, r2);
    PyObject *rc = item ? PyObject_CallMethodOneArg(res, str_append, item) : NULL;
    Py_XDECREF(item);
    if (!rc || !attr_double(alt, str_sum_r2, &total))
        goto fail;
    Py_DECREF(rc);
    total += r2;
    const double limit = s_meas - window;
    Py_ssize_t n;
    for (;;) {
        if ((n = PyObject_Size(res)) < 0)
            goto fail;
        if (n == 0)
            break;
        PyObject *first = PySequence_GetItem(res, 0);
        if (!first)
            goto fail;
        if (!PyTuple_Check(first) || PyTuple_GET_SIZE(first) != 2) {
            Py_DECREF(first);
            PyErr_SetString(PyExc_TypeError, "residuals: (s, r2) pairs");
            goto fail;
        }
        const double s0 = PyFloat_AsDouble(PyTuple_GET_ITEM(first, 0));
        Py_DECREF(first);
        if (s0 == -1.0 && PyErr_Occurred())
            goto fail;
        if (!(s0 < limit))
            break;
        PyObject *old = PyObject_CallMethodNoArgs(res, str_popleft);
        if (!old)
            goto fail;
        const double r0 = PyTuple_Check(old) && PyTuple_GET_SIZE(old) == 2 ?
            PyFloat_AsDouble(PyTuple_GET_ITEM(old, 1)) : -1.0;
        const int bad = !PyTuple_Check(old) || PyTuple_GET_SIZE(old) != 2;
        Py_DECREF(old);
        if (bad) {
            PyErr_SetString(PyExc_TypeError, "residuals: (s, r2) pairs");
            goto fail;
        }
        if (r0 == -1.0 && PyErr_Occurred())
            goto fail;
        total -= r0;
    }
    Py_DECREF(res);
    return set_double(alt, str_sum_r2, total) &&
        set_double(alt, str_sigma0, n ? sqrt((0.0 > total ? 0.0 : total) / (double)n)
                                      : INFINITY);
fail:
    Py_DECREF(res);
    return 0;
}

/* σ0 of the window after (s_meas, r2) would come in: the light epoch's lost-gate test. */
static int sigma0_after(PyObject *alt, double s_meas, double r2, double window, double *out)
{
    double total;
    if (!attr_double(alt, str_sum_r2, &total))
        return 0;
    total += r2;
    PyObject *res = PyObject_GetAttr(alt, str_residuals);
    if (!res)
        return 0;
    const Py_ssize_t size = PyObject_Size(res);
    if (size < 0) {
        Py_DECREF(res);
        return 0;
    }
    const Py_ssize_t n = size + 1;
    Py_ssize_t k = 0;
    const double limit = s_meas - window;
    while (k < n - 1) {
        PyObject *item = PySequence_GetItem(res, k);
        if (!item || !PyTuple_Check(item) || PyTuple_GET_SIZE(item) != 2) {
            if (item) {
                Py_DECREF(item);
                PyErr_SetString(PyExc_TypeError, "residuals: (s, r2) pairs");
            }
            Py_DECREF(res);
            return 0;
        }
        const double s0 = PyFloat_AsDouble(PyTuple_GET_ITEM(item, 0));
        const double r0 = PyFloat_AsDouble(PyTuple_GET_ITEM(item, 1));
        Py_DECREF(item);
        if (PyErr_Occurred()) {
            Py_DECREF(res);
            return 0;
        }
        if (!(s0 < limit))
            break;
        total -= r0;
        k++;
    }
    Py_DECREF(res);
    *out = sqrt((0.0 > total ? 0.0 : total) / (double)(n - k));
    return 1;
}

static int fix_args(PyObject *tuple, GnssFixArgs *f)
{
    if (!PyTuple_Check(tuple) || PyTuple_GET_SIZE(tuple) != 10) {
        PyErr_SetString(PyExc_TypeError, "fix: a 10-tuple");
        return 0;
    }
    double *slots[10] = {&f->gx, &f->gy, &f->d, NULL, &f->disp_len, &f->s_meas, &f->window,
                         &f->weight, &f->dweight, &f->fit_gate};
    for (int q = 0; q < 10; q++) {
        if (!slots[q])
            continue;
        *slots[q] = PyFloat_AsDouble(PyTuple_GET_ITEM(tuple, q));
        if (*slots[q] == -1.0 && PyErr_Occurred())
            return 0;
    }
    PyObject *disp = PyTuple_GET_ITEM(tuple, 3);
    f->has_disp = disp != Py_None;
    if (f->has_disp) {
        if (!PyTuple_Check(disp) || PyTuple_GET_SIZE(disp) != 2) {
            PyErr_SetString(PyExc_TypeError, "fix: disp a pair or None");
            return 0;
        }
        f->dispx = PyFloat_AsDouble(PyTuple_GET_ITEM(disp, 0));
        f->dispy = PyFloat_AsDouble(PyTuple_GET_ITEM(disp, 1));
        if (PyErr_Occurred())
            return 0;
    }
    return 1;
}

enum { ONE_ERROR = -1, ONE_OK = 0, ONE_DECLINED = 1, ONE_MISSING = 2 };

/* One alternative of gnss_match (*missing: a new reference, with ONE_MISSING). */
static int match_one(PyObject *segs, PyObject *pts, PyObject *alt, const GnssFixArgs *f,
                     int evidence_too, double hard2, double lost, PyObject **missing)
{
    double alt_s, s_new, dist, heading, evidence;
    if (!attr_double(alt, str_s, &alt_s))
        return ONE_ERROR;
    const int st = gnss_project(segs, pts, alt, f, alt_s, &s_new, &dist, &heading, missing);
    if (st == MATCH_ERROR)
        return ONE_ERROR;
    if (st == MATCH_MISSING)
        return ONE_MISSING;
    double r2 = dist * dist;
    if (f->weight != 0.0) {
        const double dt = s_new - alt_s - f->d;
        r2 += f->weight * dt * dt;
    }
    if (f->has_disp) {
        const double ex = f->dispx - f->disp_len * cos(heading);
        const double ey = f->dispy - f->disp_len * sin(heading);
        r2 += f->dweight * (ex * ex + ey * ey);
    }
    if (!isinf(hard2) || !isinf(lost)) { /* tentative: the light epoch's gates */
        double sigma;
        if (r2 > hard2)
            return ONE_DECLINED;
        if (!sigma0_after(alt, f->s_meas, r2, f->window, &sigma))
            return ONE_ERROR;
        if (sigma > lost)
            return ONE_DECLINED;
    }
    if ((evidence_too && (!attr_double(alt, str_evidence_m, &evidence) ||
                          !set_double(alt, str_evidence_m, evidence + f->d))) ||
        PyObject_SetAttr(alt, str_fit_offset, Py_None) < 0 ||
        !set_double(alt, str_s, s_new) ||
        (dist <= f->fit_gate && !set_double(alt, str_fitted_s, s_new)) ||
        !add_residual(alt, f->s_meas, r2, f->window))
        return ONE_ERROR;
    return ONE_OK;
}

static PyObject *gnss_match(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 8 || !PyDict_Check(args[0]) || !PyDict_Check(args[1]) ||
        !PyList_Check(args[2])) {
        PyErr_SetString(PyExc_TypeError, "gnss_match(segments: dict, points: dict, alts: "
                        "list, start, fix, evidence, hard2, lost)");
        return NULL;
    }
    GnssFixArgs f;
    const Py_ssize_t start = PyLong_AsSsize_t(args[3]);
    const int evidence_too = PyObject_IsTrue(args[5]);
    const double hard2 = PyFloat_AsDouble(args[6]), lost = PyFloat_AsDouble(args[7]);
    if (evidence_too < 0 || PyErr_Occurred() || !fix_args(args[4], &f) || !gnss_names())
        return NULL;
    PyObject *alts = args[2];
    Py_ssize_t i = start < 0 ? 0 : start;
    for (; i < PyList_GET_SIZE(alts); i++) {
        PyObject *missing = NULL;
        const int st = match_one(args[0], args[1], PyList_GET_ITEM(alts, i), &f,
                                 evidence_too, hard2, lost, &missing);
        if (st == ONE_ERROR)
            return NULL;
        if (st == ONE_MISSING)
            return Py_BuildValue("(nN)", i, missing);
        if (st == ONE_DECLINED)
            return PyLong_FromLong(-1);
    }
    return PyLong_FromSsize_t(i);
}

/* -------------------------------------- 6. the GNSS gate's receiver checks and heading */

/*
 * The GNSS gate's per-fix work (dissertation 8.2.3): matcher/online/gating.py, GnssGate
 * (every fix of every drive; in Python the gate was a quarter of a GNSS-only drive's matching
 * time). The operations are those of tests/oracles/gnss_gate.py, in its order (to the bit:
 * tests/online/test_gnss_gate_oracle.py). Rejections are reported as a code and numbers,
 * the caller words the diagnostic.
 *
 * gate_receiver_checks(gate, fix, params) -> (x, y, corrected) | int
 *     the receiver's own verdicts and the plane position: GnssGate._receiver_checks; the int
 *     is the failed check (1 no fix, 2 satellites, 3 HDOP, 4 correction age, 5 no correction).
 * gate_heading(gate, fix, x, y, prev, steps, dphi, standstill, params) -> float | None
 *     the fused tangent heading: GnssGate._heading (prev: the previous fix's (t_ns, x, y,
 *     corrected) or None; steps and dphi: the odometry interval since it), its σ into
 *     gate._heading_sigma, the drift learnt from the fixes' own heading (gate.drift.update).
 * gate_jump_test(fix, distance, dt, params) -> None | (code, a, b)
 *     without odometry over the interval: the implied speed (code 6: distance, Δt) and the
 *     increment against the receiver's Doppler speed × Δt (code 7: distance, expected):
 *     GnssGate._jump_test.
 * compass_deg(heading) -> float
 *     a map-plane heading (rad, counter-clockwise from east) as a compass bearing (deg),
 *     Python's float % to the bit: emit._compass_deg.
 * gate_gnss_only(gate, fix, params) -> GatedFix | (code, a, b)
 *     GnssGate._fix_gnss_only, a fix before any odometry: the checks above, the jump test
 *     (code 6: distance, Δt), the Doppler increment test (code 7: distance, expected), the
 *     heading, and the gate's state for an accepted fix.
 *
 * params: GnssGate._kernel_params (the configuration's numbers, GatedFix, and
 * LinearisedProjection.to_xy: a gate projecting with one is projected here, any other to_xy
 * is called).
 */

enum {
    P_MIN_SAT, P_MAX_HDOP, P_MAX_AGE, P_REQUIRE, P_MAX_SPEED, P_INCREMENT, P_CHORD_NOISE,
    P_MIN_CHORD_NOISE, P_MIN_CHORD, P_MIN_COURSE_SPEED, P_COURSE_SIGMA, P_COURSE_SIGMA_MPS,
    P_UERE_OTHER, P_DRIFT_MAX_SIGMA, P_D0_WALK, P_DRIFT_WALK, P_DRIFT_GATE, P_GATED,
    P_LINEAR_TO_XY, P_COUNT
};

static PyObject *g_quality, *g_mode, *g_lat, *g_lon, *g_satellites, *g_hdop,
    *g_correction_age_s, *g_speed_mps, *g_course_deg, *g_t_ns, *g_invalid, *g_corrected,
    *g_to_xy, *g_ref, *g_jac, *g_span, *g_prev_fix, *g_last_accepted, *g_still,
    *g_increment_noise, *g_increment_sigma, *g_learn_drift, *g_drift, *g_update, *g_odo_phi,
    *g_odo_s, *g_dr_heading_known, *g_dr, *g_phi, *g_heading_sigma, *g_heading_rate_sigma,
    *g_uere_m, *g_consecutive, *g_agreeing, *g_jump_seen, *g_accepted, *g_x, *g_y,
    *g_distance, *g_two, *g_zero, *g_one;

static int gate_names(void)
{
    if (g_zero)
        return 1;
    if (!gnss_names())
        return 0;
#define NAME(var, text) ((var = PyUnicode_InternFromString(text)) != NULL)
    return NAME(g_quality, "quality") && NAME(g_mode, "mode") && NAME(g_lat, "lat")
        && NAME(g_lon, "lon") && NAME(g_satellites, "satellites") && NAME(g_hdop, "hdop")
        && NAME(g_correction_age_s, "correction_age_s") && NAME(g_speed_mps, "speed_mps")
        && NAME(g_course_deg, "course_deg") && NAME(g_t_ns, "t_ns")
        && NAME(g_invalid, "_invalid") && NAME(g_corrected, "_corrected")
        && NAME(g_to_xy, "to_xy") && NAME(g_ref, "_ref") && NAME(g_jac, "_jac")
        && NAME(g_span, "span") && NAME(g_prev_fix, "_prev_fix")
        && NAME(g_last_accepted, "_last_accepted") && NAME(g_still, "_still")
        && NAME(g_increment_noise, "_increment_noise")
        && NAME(g_increment_sigma, "_increment_sigma") && NAME(g_learn_drift, "learn_drift")
        && NAME(g_drift, "drift") && NAME(g_update, "update") && NAME(g_odo_phi, "_odo_phi")
        && NAME(g_odo_s, "_odo_s") && NAME(g_dr_heading_known, "_dr_heading_known")
        && NAME(g_dr, "_dr") && NAME(g_phi, "phi") && NAME(g_heading_sigma, "_heading_sigma")
        && NAME(g_heading_rate_sigma, "heading_rate_sigma") && NAME(g_uere_m, "_uere_m")
        && NAME(g_consecutive, "_consecutive") && NAME(g_agreeing, "_agreeing")
        && NAME(g_jump_seen, "_jump_seen") && NAME(g_accepted, "accepted")
        && NAME(g_x, "x") && NAME(g_y, "y") && NAME(g_distance, "distance")
        && (g_two = PyLong_FromLong(2)) != NULL && (g_one = PyLong_FromLong(1)) != NULL
        && (g_zero = PyLong_FromLong(0)) != NULL;
#undef NAME
}

/* params[i] as a double */
static int param(PyObject *params, int i, double *out)
{
    *out = PyFloat_AsDouble(PyTuple_GET_ITEM(params, i));
    return !(*out == -1.0 && PyErr_Occurred());
}

/* `getattr(obj, name) is not None` and, when so, the value as a double (-1: error) */
static int optional_double(PyObject *obj, PyObject *name, double *out)
{
    PyObject *v = PyObject_GetAttr(obj, name);
    if (!v)
        return -1;
    if (v == Py_None) {
        Py_DECREF(v);
        return 0;
    }
    *out = PyFloat_AsDouble(v);
    Py_DECREF(v);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 1;
}

/* `getattr(obj, name) <op> other` for an optional attribute: 0 when None (-1: error) */
static int optional_compare(PyObject *obj, PyObject *name, PyObject *other, int op)
{
    PyObject *v = PyObject_GetAttr(obj, name);
    if (!v)
        return -1;
    int r = v == Py_None ? 0 : PyObject_RichCompareBool(v, other, op);
    Py_DECREF(v);
    return r;
}

static int tuple_double(PyObject *t, Py_ssize_t i, double *out)
{
    *out = PyFloat_AsDouble(PyTuple_GET_ITEM(t, i));
    return !(*out == -1.0 && PyErr_Occurred());
}

/* LinearisedProjection.to_xy, or the gate's to_xy called: 1, 0 on an error */
static int plane_xy(PyObject *gate, PyObject *lon, PyObject *lat, PyObject *params,
                    double *x, double *y)
{
    PyObject *to_xy = PyObject_GetAttr(gate, g_to_xy);
    if (!to_xy)
        return 0;
    PyObject *plane = NULL;
    if (PyMethod_Check(to_xy) && PyMethod_GET_FUNCTION(to_xy) ==
        PyTuple_GET_ITEM(params, P_LINEAR_TO_XY))
        plane = PyMethod_GET_SELF(to_xy);
    if (plane) {
        double dlon = PyFloat_AsDouble(lon), dlat = PyFloat_AsDouble(lat), span;
        if (PyErr_Occurred() || !attr_double(plane, g_span, &span))
            goto fail;
        PyObject *ref = PyObject_GetAttr(plane, g_ref);
        if (!ref)
            goto fail;
        int fresh = ref != Py_None && PyTuple_Check(ref) && PyTuple_GET_SIZE(ref) == 4;
        double r[4] = {0, 0, 0, 0};
        for (int q = 0; fresh && q < 4; q++)
            if (!tuple_double(ref, q, &r[q])) {
                Py_DECREF(ref);
                goto fail;
            }
        Py_DECREF(ref);
        if (fresh && !(fabs(dlon - r[0]) > span) && !(fabs(dlat - r[1]) > span)) {
            PyObject *jac = PyObject_GetAttr(plane, g_jac);
            double j[4];
            if (!jac)
                goto fail;
            if (!PyTuple_Check(jac) || PyTuple_GET_SIZE(jac) != 4) {
                Py_DECREF(jac);
                PyErr_SetString(PyExc_TypeError, "LinearisedProjection._jac: a 4-tuple");
                goto fail;
            }
            for (int q = 0; q < 4; q++)
                if (!tuple_double(jac, q, &j[q])) {
                    Py_DECREF(jac);
                    goto fail;
                }
            Py_DECREF(jac);
            const double dl = dlon - r[0], dp = dlat - r[1];
            *x = r[2] + j[0] * dl + j[1] * dp;
            *y = r[3] + j[2] * dl + j[3] * dp;
            Py_DECREF(to_xy);
            return 1;
        }
    }
    /* a new reference point, or another projection: the Python call */
    PyObject *argv[2] = {lon, lat};
    PyObject *xy = PyObject_Vectorcall(to_xy, argv, 2, NULL);
    Py_DECREF(to_xy);
    if (!xy)
        return 0;
    PyObject *seq = PySequence_Fast(xy, "to_xy: an (x, y) pair");
    Py_DECREF(xy);
    if (!seq)
        return 0;
    int ok = PySequence_Fast_GET_SIZE(seq) == 2;
    if (ok) {
        *x = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, 0));
        *y = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, 1));
        ok = !PyErr_Occurred();
    } else {
        PyErr_SetString(PyExc_TypeError, "to_xy: an (x, y) pair");
    }
    Py_DECREF(seq);
    return ok;
fail:
    Py_DECREF(to_xy);
    return 0;
}

/* GnssGate._receiver_checks: 0 passed (x, y, *corrected set), a check's code, -1 error */
static int receiver_checks(PyObject *gate, PyObject *fix, PyObject *params, double *x,
                           double *y, int *corrected)
{
    PyObject *quality = PyObject_GetAttr(fix, g_quality);
    if (!quality)
        return -1;
    int code = -1;
    PyObject *invalid = PyObject_GetAttr(gate, g_invalid), *lat = NULL, *lon = NULL;
    if (!invalid)
        goto done;
    int bad = PyObject_RichCompareBool(quality, invalid, Py_EQ);
    Py_DECREF(invalid);
    if (bad < 0)
        goto done;
    if (!bad && (bad = optional_compare(fix, g_mode, g_two, Py_LT)) < 0)
        goto done;
    if (!(lat = PyObject_GetAttr(fix, g_lat)) || !(lon = PyObject_GetAttr(fix, g_lon)))
        goto done;
    if (!bad) {
        const double dlat = PyFloat_AsDouble(lat), dlon = PyFloat_AsDouble(lon);
        if (PyErr_Occurred())
            goto done;
        bad = !(isfinite(dlat) && isfinite(dlon));
    }
    if (bad) {
        code = 1;
        goto done;
    }
    if (!plane_xy(gate, lon, lat, params, x, y))
        goto done;
    if ((bad = optional_compare(fix, g_satellites, PyTuple_GET_ITEM(params, P_MIN_SAT),
                                Py_LT)) != 0) {
        code = bad < 0 ? -1 : 2;
        goto done;
    }
    if ((bad = optional_compare(fix, g_hdop, PyTuple_GET_ITEM(params, P_MAX_HDOP),
                                Py_GT)) != 0) {
        code = bad < 0 ? -1 : 3;
        goto done;
    }
    PyObject *corrected_set = PyObject_GetAttr(gate, g_corrected);
    if (!corrected_set)
        goto done;
    *corrected = PySequence_Contains(corrected_set, quality);
    Py_DECREF(corrected_set);
    if (*corrected < 0)
        goto done;
    if (*corrected && (bad = optional_compare(fix, g_correction_age_s,
                                              PyTuple_GET_ITEM(params, P_MAX_AGE),
                                              Py_GT)) != 0) {
        code = bad < 0 ? -1 : 4;
        goto done;
    }
    const int require = PyObject_IsTrue(PyTuple_GET_ITEM(params, P_REQUIRE));
    if (require < 0)
        goto done;
    code = require && !*corrected ? 5 : 0;
done:
    Py_DECREF(quality);
    Py_XDECREF(lat);
    Py_XDECREF(lon);
    return code;
}

static int check_params(PyObject *params)
{
    if (!PyTuple_Check(params) || PyTuple_GET_SIZE(params) != P_COUNT) {
        PyErr_SetString(PyExc_TypeError, "params: GnssGate._kernel_params");
        return 0;
    }
    return gate_names();
}

static PyObject *gate_receiver_checks(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "gate_receiver_checks(gate, fix, params)");
        return NULL;
    }
    if (!check_params(args[2]))
        return NULL;
    double x, y;
    int corrected = 0;
    const int code = receiver_checks(args[0], args[1], args[2], &x, &y, &corrected);
    if (code < 0)
        return NULL;
    if (code)
        return PyLong_FromLong(code);
    return Py_BuildValue("(ddO)", x, y, corrected ? Py_True : Py_False);
}

/* _fuse_headings: (heading, sigma) updated by each measured (h, sig) from index `from` on */
static int fuse(double *heading, double *sigma, const double mh[2], const double ms[2],
                int from, int n)
{
    for (int i = from; i < n; i++) {
        const double gain = *sigma * *sigma / (*sigma * *sigma + ms[i] * ms[i]);
        *heading += gain * remainder(mh[i] - *heading, 2.0 * M_PI);
        double norm;
        if (!py_hypot(*sigma, ms[i], &norm))
            return 0;
        *sigma = *sigma * ms[i] / norm;
    }
    return 1;
}

/* GnssGate._heading: 1 with *known set (0: None), 0 on an error */
static int gate_heading_c(PyObject *gate, PyObject *fix, double x, double y, PyObject *prev,
                          Py_ssize_t steps, double dphi, int standstill, PyObject *params,
                          double *heading_out, int *known)
{
    PyObject *last = PyObject_GetAttr(gate, g_last_accepted);
    if (!last)
        return 0;
    int ok = 0;
    *known = 0;
    if (last != Py_None && (!PyTuple_Check(last) || PyTuple_GET_SIZE(last) != 7)) {
        PyErr_SetString(PyExc_TypeError, "_last_accepted: a GatedFix");
        goto done;
    }
    if (standstill) { /* the last heading */
        if (last != Py_None) {
            PyObject *h = PyTuple_GET_ITEM(last, 5);
            if (h != Py_None) {
                *heading_out = PyFloat_AsDouble(h);
                if (*heading_out == -1.0 && PyErr_Occurred())
                    goto done;
                *known = 1;
            }
        }
        ok = 1;
        goto done;
    }
    double mh[2], ms[2];
    int n = 0;
    double chord_noise, min_noise, min_chord;
    PyObject *noise = PyObject_GetAttr(gate, g_increment_noise);
    if (!noise)
        goto done;
    const Py_ssize_t n_noise = PyObject_Size(noise);
    Py_DECREF(noise);
    if (n_noise < 0)
        goto done;
    if (n_noise >= 3) {
        PyObject *v = PyObject_CallMethodNoArgs(gate, g_increment_sigma);
        if (!v)
            goto done;
        chord_noise = PyFloat_AsDouble(v);
        Py_DECREF(v);
        if (chord_noise == -1.0 && PyErr_Occurred())
            goto done;
    } else if (!param(params, P_CHORD_NOISE, &chord_noise)) {
        goto done;
    }
    if (!param(params, P_MIN_CHORD_NOISE, &min_noise) || !param(params, P_MIN_CHORD, &min_chord))
        goto done;
    if (min_noise > chord_noise)
        chord_noise = min_noise;
    long long prev_t = 0, last_t = 0;
    if (prev != Py_None) {
        if (!PyTuple_Check(prev) || PyTuple_GET_SIZE(prev) < 3) {
            PyErr_SetString(PyExc_TypeError, "prev: (t_ns, x, y, ...)");
            goto done;
        }
        prev_t = PyLong_AsLongLong(PyTuple_GET_ITEM(prev, 0));
        if (prev_t == -1 && PyErr_Occurred())
            goto done;
    }
    if (last != Py_None) {
        last_t = PyLong_AsLongLong(PyTuple_GET_ITEM(last, 0));
        if (last_t == -1 && PyErr_Occurred())
            goto done;
    }
    const int from_last = last != Py_None && prev != Py_None && prev_t == last_t;
    if (prev != Py_None && steps > 0) {
        double px, py;
        if (!tuple_double(prev, 1, &px) || !tuple_double(prev, 2, &py))
            goto done;
        const double dx = x - px, dy = y - py;
        double chord;
        if (!py_hypot(dx, dy, &chord))
            goto done;
        if (chord >= min_chord) { /* tangent_heading: the chord plus half the turn */
            mh[n] = atan2(dy, dx) + 0.5 * dphi;
            ms[n++] = chord_noise / chord;
        }
    } else if (from_last) {
        double lx, ly;
        if (!tuple_double(last, 1, &lx) || !tuple_double(last, 2, &ly))
            goto done;
        const double dx = x - lx, dy = y - ly;
        double chord;
        if (!py_hypot(dx, dy, &chord))
            goto done;
        if (chord >= min_chord) {
            mh[n] = atan2(dy, dx);
            ms[n++] = chord_noise / chord;
        }
    }
    double speed = 0.0, course = 0.0, min_speed;
    int has_speed, has_course;
    if ((has_speed = optional_double(fix, g_speed_mps, &speed)) < 0 ||
        (has_course = optional_double(fix, g_course_deg, &course)) < 0 ||
        !param(params, P_MIN_COURSE_SPEED, &min_speed))
        goto done;
    if (!has_speed) /* fix.speed_mps or 0.0 */
        speed = 0.0;
    if (has_course && speed > min_speed) {
        double c_sigma, c_mps;
        if (!param(params, P_COURSE_SIGMA, &c_sigma) || !param(params, P_COURSE_SIGMA_MPS, &c_mps))
            goto done;
        mh[n] = (90.0 - course) * (M_PI / 180.0); /* math.radians */
        ms[n++] = c_sigma + c_mps / speed;
    }
    if (!n) {
        ok = 1;
        goto done;
    }
    PyObject *learn_obj = PyObject_GetAttr(gate, g_learn_drift);
    if (!learn_obj)
        goto done;
    const int learn = PyObject_IsTrue(learn_obj);
    Py_DECREF(learn_obj);
    if (learn < 0)
        goto done;
    if (learn && from_last) { /* _learn_drift: the fixes' own heading, variance weighted */
        double h = mh[0], sg = ms[0], max_sigma;
        if (!fuse(&h, &sg, mh, ms, 1, n) || !param(params, P_DRIFT_MAX_SIGMA, &max_sigma))
            goto done;
        if (sg <= max_sigma) {
            PyObject *drift = PyObject_GetAttr(gate, g_drift);
            if (!drift)
                goto done;
            PyObject *argv[8] = {drift, PyObject_GetAttr(gate, g_odo_phi),
                                 PyObject_GetAttr(gate, g_odo_s), PyFloat_FromDouble(h),
                                 PyFloat_FromDouble(sg), PyTuple_GET_ITEM(params, P_D0_WALK),
                                 PyTuple_GET_ITEM(params, P_DRIFT_WALK),
                                 PyTuple_GET_ITEM(params, P_DRIFT_GATE)};
            PyObject *r = NULL;
            if (argv[1] && argv[2] && argv[3] && argv[4])
                r = PyObject_VectorcallMethod(g_update, argv, 8, NULL);
            for (int q = 1; q < 5; q++)
                Py_XDECREF(argv[q]);
            Py_DECREF(drift);
            if (!r)
                goto done;
            Py_DECREF(r);
        }
    }
    double heading, sigma;
    int first = 0;
    PyObject *known_obj = PyObject_GetAttr(gate, g_dr_heading_known);
    if (!known_obj)
        goto done;
    const int dr_known = PyObject_IsTrue(known_obj);
    Py_DECREF(known_obj);
    if (dr_known < 0)
        goto done;
    if (dr_known && last != Py_None) {
        long long t_ns = 0;
        PyObject *t = PyObject_GetAttr(fix, g_t_ns);
        if (!t)
            goto done;
        t_ns = PyLong_AsLongLong(t);
        Py_DECREF(t);
        if (t_ns == -1 && PyErr_Occurred())
            goto done;
        const double elapsed = (double)(t_ns - last_t) * 1e-9;
        double rate;
        PyObject *dr = PyObject_GetAttr(gate, g_dr);
        if (!dr)
            goto done;
        const int got = attr_double(dr, g_phi, &heading);
        Py_DECREF(dr);
        if (!got || !attr_double(gate, g_heading_sigma, &sigma) ||
            !attr_double(gate, g_heading_rate_sigma, &rate))
            goto done;
        sigma = sigma + rate * elapsed;
    } else {
        heading = mh[0];
        sigma = ms[0];
        first = 1;
    }
    if (!fuse(&heading, &sigma, mh, ms, first, n) || !set_double(gate, g_heading_sigma, sigma))
        goto done;
    *heading_out = remainder(heading, 2.0 * M_PI);
    *known = 1;
    ok = 1;
done:
    Py_DECREF(last);
    return ok;
}

static PyObject *gate_heading(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 9) {
        PyErr_SetString(PyExc_TypeError, "gate_heading(gate, fix, x, y, prev, steps, dphi, "
                        "standstill, params)");
        return NULL;
    }
    const double x = PyFloat_AsDouble(args[2]), y = PyFloat_AsDouble(args[3]);
    const Py_ssize_t steps = PyLong_AsSsize_t(args[5]);
    const double dphi = PyFloat_AsDouble(args[6]);
    const int standstill = PyObject_IsTrue(args[7]);
    if (PyErr_Occurred() || standstill < 0 || !check_params(args[8]))
        return NULL;
    double heading;
    int known;
    if (!gate_heading_c(args[0], args[1], x, y, args[4], steps, dphi, standstill, args[8],
                        &heading, &known))
        return NULL;
    if (!known)
        Py_RETURN_NONE;
    return PyFloat_FromDouble(heading);
}

/* GnssGate._jump_test: None, or the rejection (6, distance, Δt) | (7, distance, expected) */
static PyObject *jump_test(PyObject *fix, double d_gnss, double dt, PyObject *params)
{
    double max_speed, increment, speed;
    if (!param(params, P_MAX_SPEED, &max_speed))
        return NULL;
    if (d_gnss / dt > max_speed) /* the implied speed */
        return Py_BuildValue("(idd)", 6, d_gnss, dt);
    const int has_speed = optional_double(fix, g_speed_mps, &speed);
    if (has_speed < 0 || !param(params, P_INCREMENT, &increment))
        return NULL;
    if (has_speed) { /* the increment against the receiver's Doppler speed × Δt */
        const double expect = speed * dt;
        const double half = 0.5 * expect;
        if (fabs(d_gnss - expect) > (half > increment ? half : increment))
            return Py_BuildValue("(idd)", 7, d_gnss, expect);
    }
    Py_RETURN_NONE;
}

static PyObject *gate_jump_test(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "gate_jump_test(fix, d_gnss, dt, params)");
        return NULL;
    }
    const double d_gnss = PyFloat_AsDouble(args[1]), dt = PyFloat_AsDouble(args[2]);
    if (PyErr_Occurred() || !check_params(args[3]))
        return NULL;
    return jump_test(args[0], d_gnss, dt, args[3]);
}

/* compass_deg(heading) -> float: emit._compass_deg, (90° - heading in degrees) mod 360 */
static double compass(double heading)
{
    double v = fmod(90.0 - heading * (180.0 / M_PI), 360.0); /* Python's float % */
    if (v) {
        if (v < 0)
            v += 360.0;
    } else {
        v = 0.0;
    }
    return v;
}

static PyObject *compass_deg(PyObject *self, PyObject *arg)
{
    (void)self;
    const double h = PyFloat_AsDouble(arg);
    if (h == -1.0 && PyErr_Occurred())
        return NULL;
    return PyFloat_FromDouble(compass(h));
}

static PyObject *gate_gnss_only(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "gate_gnss_only(gate, fix, params)");
        return NULL;
    }
    PyObject *gate = args[0], *fix = args[1], *params = args[2];
    if (!check_params(params))
        return NULL;
    double x, y;
    int corrected = 0;
    const int code = receiver_checks(gate, fix, params, &x, &y, &corrected);
    if (code < 0)
        return NULL;
    if (code)
        return Py_BuildValue("(idd)", code, 0.0, 0.0);
    PyObject *t = PyObject_GetAttr(fix, g_t_ns);
    if (!t)
        return NULL;
    PyObject *out = NULL, *last = NULL, *prev = NULL, *gated = NULL;
    const long long t_ns = PyLong_AsLongLong(t);
    if (t_ns == -1 && PyErr_Occurred())
        goto done;
    if (!(last = PyObject_GetAttr(gate, g_last_accepted)) ||
        !(prev = PyObject_GetAttr(gate, g_prev_fix)))
        goto done;
    {
        PyObject *now = Py_BuildValue("(OddO)", t, x, y, corrected ? Py_True : Py_False);
        if (!now)
            goto done;
        const int rc = PyObject_SetAttr(gate, g_prev_fix, now);
        Py_DECREF(now);
        if (rc < 0)
            goto done;
    }
    if (last != Py_None) {
        if (!PyTuple_Check(last) || PyTuple_GET_SIZE(last) != 7) {
            PyErr_SetString(PyExc_TypeError, "_last_accepted: a GatedFix");
            goto done;
        }
        const long long last_t = PyLong_AsLongLong(PyTuple_GET_ITEM(last, 0));
        double lx, ly;
        if ((last_t == -1 && PyErr_Occurred()) || !tuple_double(last, 1, &lx) ||
            !tuple_double(last, 2, &ly))
            goto done;
        if (t_ns > last_t) {
            double d_gnss;
            if (!py_hypot(x - lx, y - ly, &d_gnss) ||
                !(out = jump_test(fix, d_gnss, (double)(t_ns - last_t) * 1e-9, params)))
                goto done;
            if (out != Py_None)
                goto done;
            Py_CLEAR(out);
        }
    }
    double heading;
    int known;
    if (!gate_heading_c(gate, fix, x, y, prev, 0, 0.0, 0, params, &heading, &known))
        goto done;
    {
        PyObject *still = PyObject_GetAttr(gate, g_still);
        if (!still)
            goto done;
        const int rc = PyList_Check(still) && PyList_GET_SIZE(still) ?
            PyList_SetSlice(still, 0, PyList_GET_SIZE(still), NULL) : 0;
        Py_DECREF(still);
        if (rc < 0)
            goto done;
    }
    double uere, hdop;
    {
        PyObject *table = PyObject_GetAttr(gate, g_uere_m), *quality = NULL;
        if (!table)
            goto done;
        PyObject *hit = NULL;
        if ((quality = PyObject_GetAttr(fix, g_quality)) != NULL) {
            hit = PyDict_Check(table) ? PyDict_GetItemWithError(table, quality) : NULL;
            Py_DECREF(quality);
        }
        int got = 0;
        if (hit) {
            uere = PyFloat_AsDouble(hit);
            got = !(uere == -1.0 && PyErr_Occurred());
        } else if (!PyErr_Occurred()) {
            got = param(params, P_UERE_OTHER, &uere);
        }
        Py_DECREF(table);
        if (!got)
            goto done;
    }
    const int has_hdop = optional_double(fix, g_hdop, &hdop);
    if (has_hdop < 0)
        goto done;
    const double sigma_m = uere * (has_hdop && hdop > 0 ? hdop : 1.5);
    PyTypeObject *gated_type = (PyTypeObject *)PyTuple_GET_ITEM(params, P_GATED);
    if (!PyType_Check(gated_type) || !PyType_IsSubtype(gated_type, &PyTuple_Type)) {
        PyErr_SetString(PyExc_TypeError, "params: GatedFix, a tuple type");
        goto done;
    }
    if (!(gated = gated_type->tp_alloc(gated_type, 7)))
        goto done;
    {
        PyObject *items[7] = {t, PyFloat_FromDouble(x), PyFloat_FromDouble(y), fix, Py_False,
                              known ? PyFloat_FromDouble(heading) : Py_None,
                              PyFloat_FromDouble(sigma_m)};
        Py_INCREF(t);
        Py_INCREF(fix);
        Py_INCREF(Py_False);
        if (!known)
            Py_INCREF(Py_None);
        for (int q = 0; q < 7; q++) {
            if (!items[q]) {
                for (int r = 0; r < 7; r++)
                    Py_XDECREF(items[r]);
                goto done;
            }
        }
        for (int q = 0; q < 7; q++)
            PyTuple_SET_ITEM(gated, q, items[q]);
    }
    PyObject *dr = PyObject_GetAttr(gate, g_dr);
    if (!dr)
        goto done;
    long accepted;
    {
        PyObject *count = PyObject_GetAttr(gate, g_accepted);
        if (!count) {
            Py_DECREF(dr);
            goto done;
        }
        accepted = PyLong_AsLong(count);
        Py_DECREF(count);
    }
    PyObject *one_more = accepted == -1 && PyErr_Occurred() ? NULL :
        PyLong_FromLong(accepted + 1);
    const int ok = one_more &&
        PyObject_SetAttr(gate, g_consecutive, Py_True) == 0 &&
        PyObject_SetAttr(gate, g_agreeing, g_zero) == 0 &&
        PyObject_SetAttr(gate, g_jump_seen, Py_False) == 0 &&
        PyObject_SetAttr(gate, g_last_accepted, gated) == 0 &&
        PyObject_SetAttr(dr, g_x, PyTuple_GET_ITEM(gated, 1)) == 0 && /* DeadReckoning.reset */
        PyObject_SetAttr(dr, g_y, PyTuple_GET_ITEM(gated, 2)) == 0 &&
        (!known || PyObject_SetAttr(dr, g_phi, PyTuple_GET_ITEM(gated, 5)) == 0) &&
        set_double(dr, g_distance, 0.0) &&
        (!known || PyObject_SetAttr(gate, g_dr_heading_known, Py_True) == 0) &&
        PyObject_SetAttr(gate, g_accepted, one_more) == 0;
    Py_XDECREF(one_more);
    Py_DECREF(dr);
    if (ok) {
        out = gated;
        gated = NULL;
    }
done:
    Py_DECREF(t);
    Py_XDECREF(last);
    Py_XDECREF(prev);
    Py_XDECREF(gated);
    return out;
}

/* ------------------------------------ 7. growing and locating the route alternatives */

/*
 * matcher/online/alternatives.py: extend_alternatives (every epoch; the loop, not the
 * branching, was its cost) and the route position of an alternative (Alternative.locate,
 * then EdgeGeometryCache.position: the output and the light epoch of every fix). The
 * operations are those of tests/oracles/alternatives.py, in its order (to the bit:
 * tests/online/test_alternatives_oracle.py).
 *
 * extend(alts, reach, lengths, successors, net, u_turns, cap) -> list
 *     every alternative whose route ends before ``reach`` metres ahead of it branched
 *     (alt_branch) into each successor edge (successors: dict edge -> list of edges, filled
 *     from net.successors(edge, u_turn=u_turns)); a branch at a real junction has
 *     evidence_m = min(parent's, s - link end); cap None or an int (4 cap alternatives at
 *     most, the rest kept unextended).
 * route_position(points, alt, s) -> (edge, offset, x, y, heading) | edge
 *     where arclength s of the alternative's route is (clipped to the known route), on the
 *     map plane: the edge alone when its points are not cached (points: see 5.).
 * located_edges(alts) -> list
 *     the edge each alternative is on at its own arclength.
 * alt_branch(alt, edge, length) -> Alternative: Alternative.branch.
 * alt_locate(alt, s) -> (edge, offset), alt_add_residual(alt, s_measured, r2, window_m)
 *     Alternative.locate and Alternative.add_residual (one home for both: 5. uses them).
 */

static PyObject *str_successors, *str_u_turn;

static int extend_names(void)
{
    if (str_u_turn)
        return 1;
    return gnss_names() && (str_successors = PyUnicode_InternFromString("successors"))
        && (str_u_turn = PyUnicode_InternFromString("u_turn"));
}

static PyObject *b_slots[17], *b_copy;

/*
 * Alternative.branch: a child onto edge ``edge`` (``length`` m) after the alternative's
 * current link, the parent's history shared (a persistent linked list: one new RouteLink),
 * its residual window copied, every other slot the parent's or reset for a new route
 * (profile, route_cache, last_fit). Both objects are made as their classes make them
 * (object.__new__ and object.__setattr__ per slot: RouteLink is a frozen slots dataclass).
 */
static PyObject *branch_alt(PyObject *alt, PyObject *edge, PyObject *length)
{
    if (!b_copy) {
        static const char *names[17] = {"s", "_sum_r2", "sigma0", "evidence_m", "origin_s",
                                        "fitted_s", "fit_start", "profile_rank",
                                        "along_sigma", "fix_state", "fit_offset", "profile",
                                        "route_cache", "last_fit", "residuals", "link",
                                        "parent"};
        for (int q = 0; q < 17; q++)
            if (!(b_slots[q] = PyUnicode_InternFromString(names[q])))
                return NULL;
        if (!(b_copy = PyUnicode_InternFromString("copy")))
            return NULL;
    }
    PyObject *link = PyObject_GetAttr(alt, str_link), *child = NULL, *new_link = NULL,
             *start = NULL, *residuals = NULL, *copied = NULL;
    double s0, len0;
    if (!link || !attr_double(link, str_start_s, &s0) || !attr_double(link, str_length, &len0))
        goto fail;
    PyTypeObject *link_type = Py_TYPE(link), *alt_type = Py_TYPE(alt);
    if (!(new_link = link_type->tp_alloc(link_type, 0)) ||
        !(start = PyFloat_FromDouble(s0 + len0)) ||
        PyObject_GenericSetAttr(new_link, str_edge, edge) < 0 ||
        PyObject_GenericSetAttr(new_link, str_start_s, start) < 0 ||
        PyObject_GenericSetAttr(new_link, str_length, length) < 0 ||
        PyObject_GenericSetAttr(new_link, b_slots[16], link) < 0)
        goto fail;
    if (!(child = alt_type->tp_alloc(alt_type, 0)) ||
        PyObject_GenericSetAttr(child, b_slots[15], new_link) < 0 ||
        !(residuals = PyObject_GetAttr(alt, b_slots[14])) ||
        !(copied = PyObject_CallMethodNoArgs(residuals, b_copy)) ||
        PyObject_GenericSetAttr(child, b_slots[14], copied) < 0)
        goto fail;
    for (int q = 0; q < 11; q++) { /* the parent's */
        PyObject *v = PyObject_GetAttr(alt, b_slots[q]);
        const int rc = v ? PyObject_GenericSetAttr(child, b_slots[q], v) : -1;
        Py_XDECREF(v);
        if (rc < 0)
            goto fail;
    }
    for (int q = 11; q < 14; q++) /* a new route: its own profile, route cache and fit */
        if (PyObject_GenericSetAttr(child, b_slots[q], Py_None) < 0)
            goto fail;
    Py_DECREF(link);
    Py_DECREF(new_link);
    Py_DECREF(start);
    Py_DECREF(residuals);
    Py_DECREF(copied);
    return child;
fail:
    Py_XDECREF(link);
    Py_XDECREF(child);
    Py_XDECREF(new_link);
    Py_XDECREF(start);
    Py_XDECREF(residuals);
    Py_XDECREF(copied);
    return NULL;
}

static PyObject *alt_branch(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "alt_branch(alt, edge, length)");
        return NULL;
    }
    if (!extend_names())
        return NULL;
    return branch_alt(args[0], args[1], args[2]);
}

static PyObject *net_successors(PyObject *net, PyObject *edge, PyObject *u_turns);

static PyObject *extend(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 7 || !PyList_Check(args[0]) || !PyDict_Check(args[3])) {
        PyErr_SetString(PyExc_TypeError, "extend(alts: list, reach, lengths, successors: "
                        "dict, net, u_turns, cap)");
        return NULL;
    }
    const double reach = PyFloat_AsDouble(args[1]);
    if ((reach == -1.0 && PyErr_Occurred()) || !extend_names())
        return NULL;
    PyObject *lengths = args[2], *known = args[3], *net = args[4], *u_turns = args[5];
    Py_ssize_t cap = -1;
    if (args[6] != Py_None && (cap = PyLong_AsSsize_t(args[6])) == -1 && PyErr_Occurred())
        return NULL;
    PyObject *out = PyList_New(0);
    PyObject *todo = PyList_GetSlice(args[0], 0, PyList_GET_SIZE(args[0]));
    if (!out || !todo)
        goto fail;
    while (PyList_GET_SIZE(todo)) {
        const Py_ssize_t last = PyList_GET_SIZE(todo) - 1;
        PyObject *alt = PyList_GET_ITEM(todo, last);
        Py_INCREF(alt);
        if (PyList_SetSlice(todo, last, last + 1, NULL) < 0) { /* todo.pop() */
            Py_DECREF(alt);
            goto fail;
        }
        double start, length, s;
        PyObject *link = PyObject_GetAttr(alt, str_link), *edge = NULL;
        int ok = link && attr_double(link, str_start_s, &start) &&
            attr_double(link, str_length, &length) && attr_double(alt, str_s, &s) &&
            (edge = PyObject_GetAttr(link, str_edge)) != NULL;
        Py_XDECREF(link);
        if (!ok) {
            Py_XDECREF(edge);
            Py_DECREF(alt);
            goto fail;
        }
        if (start + length >= s + reach) {
            Py_DECREF(edge);
            ok = PyList_Append(out, alt) == 0;
            Py_DECREF(alt);
            if (!ok)
                goto fail;
            continue;
        }
        PyObject *succ = PyDict_GetItemWithError(known, edge); /* borrowed */
        if (succ) {
            Py_INCREF(succ);
        } else if (!PyErr_Occurred()) {
            succ = net_successors(net, edge, u_turns); /* (12.) */
            if (succ && PyDict_SetItem(known, edge, succ) < 0)
                Py_CLEAR(succ);
        }
        Py_DECREF(edge);
        if (!succ) {
            Py_DECREF(alt);
            goto fail;
        }
        PyObject *seq = PySequence_Fast(succ, "successors: a sequence");
        Py_DECREF(succ);
        if (!seq) {
            Py_DECREF(alt);
            goto fail;
        }
        const Py_ssize_t m = PySequence_Fast_GET_SIZE(seq);
        if (m == 0) { /* dead end or map border: the alternative stays as it is */
            Py_DECREF(seq);
            ok = PyList_Append(out, alt) == 0;
            Py_DECREF(alt);
            if (!ok)
                goto fail;
            continue;
        }
        double evidence = 0.0;
        if (m > 1 && !attr_double(alt, str_evidence_m, &evidence)) {
            Py_DECREF(seq);
            Py_DECREF(alt);
            goto fail;
        }
        for (Py_ssize_t i = 0; i < m && ok; i++) {
            PyObject *e = PySequence_Fast_GET_ITEM(seq, i);
            PyObject *e_int = PyNumber_Long(e);
            PyObject *len_e = e_int ? PyObject_GetItem(lengths, e) : NULL;
            PyObject *child = len_e ? branch_alt(alt, e_int, len_e) : NULL;
            Py_XDECREF(e_int);
            Py_XDECREF(len_e);
            /* a real junction: evidence about this branch starts when the vehicle passes
               the junction, which is still ahead (negative distance) */
            const double ahead = s - (start + length);
            ok = child && (m == 1 || set_double(child, str_evidence_m,
                                                ahead < evidence ? ahead : evidence)) &&
                PyList_Append(todo, child) == 0;
            Py_XDECREF(child);
        }
        Py_DECREF(seq);
        Py_DECREF(alt);
        if (!ok)
            goto fail;
        if (cap >= 0 && PyList_GET_SIZE(todo) + PyList_GET_SIZE(out) > 4 * cap) {
            /* bound the branching in dense networks */
            if (PyList_SetSlice(out, PyList_GET_SIZE(out), PyList_GET_SIZE(out), todo) < 0)
                goto fail;
            break;
        }
    }
    Py_DECREF(todo);
    return out;
fail:
    Py_XDECREF(out);
    Py_XDECREF(todo);
    return NULL;
}

/* Alternative.locate: the link holding s (a new reference) and the offset on it */
static PyObject *locate_link(PyObject *alt, double s, double *offset)
{
    PyObject *link = PyObject_GetAttr(alt, str_link);
    double start, length;
    while (link) {
        PyObject *parent = PyObject_GetAttr(link, str_parent);
        if (!parent || !attr_double(link, str_start_s, &start)) {
            Py_XDECREF(parent);
            Py_DECREF(link);
            return NULL;
        }
        if (parent == Py_None || !(start > s)) {
            Py_DECREF(parent);
            break;
        }
        Py_DECREF(link);
        link = parent;
    }
    if (!link)
        return NULL;
    if (!attr_double(link, str_length, &length)) {
        Py_DECREF(link);
        return NULL;
    }
    double v = s - start;
    if (0.0 > v) /* min(max(s - start, 0.0), length) */
        v = 0.0;
    if (length < v)
        v = length;
    *offset = v;
    return link;
}

static PyObject *route_position(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 3 || !PyDict_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "route_position(points: dict, alt, s)");
        return NULL;
    }
    const double s = PyFloat_AsDouble(args[2]);
    if ((s == -1.0 && PyErr_Occurred()) || !extend_names())
        return NULL;
    double offset, x, y, h;
    PyObject *link = locate_link(args[1], s, &offset);
    if (!link)
        return NULL;
    PyObject *edge = PyObject_GetAttr(link, str_edge);
    Py_DECREF(link);
    if (!edge)
        return NULL;
    PyObject *pts = PyDict_GetItemWithError(args[0], edge); /* borrowed */
    if (!pts) {
        if (PyErr_Occurred()) {
            Py_DECREF(edge);
            return NULL;
        }
        return edge;
    }
    if (!edge_position(pts, offset, &x, &y, &h)) {
        Py_DECREF(edge);
        return NULL;
    }
    return Py_BuildValue("(Ndddd)", edge, offset, x, y, h);
}

/* alt_locate(alt, s) -> (edge, offset): Alternative.locate */
static PyObject *alt_locate(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "alt_locate(alt, s)");
        return NULL;
    }
    const double s = PyFloat_AsDouble(args[1]);
    double offset;
    if ((s == -1.0 && PyErr_Occurred()) || !extend_names())
        return NULL;
    PyObject *link = locate_link(args[0], s, &offset);
    PyObject *edge = link ? PyObject_GetAttr(link, str_edge) : NULL;
    Py_XDECREF(link);
    return edge ? Py_BuildValue("(Nd)", edge, offset) : NULL;
}

/* alt_add_residual(alt, s_measured, r2, window_m): Alternative.add_residual (5.) */
static PyObject *alt_add_residual(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "alt_add_residual(alt, s_measured, r2, window_m)");
        return NULL;
    }
    const double s = PyFloat_AsDouble(args[1]), r2 = PyFloat_AsDouble(args[2]),
                 window = PyFloat_AsDouble(args[3]);
    if (PyErr_Occurred() || !gnss_names() || !add_residual(args[0], s, r2, window))
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *located_edges(PyObject *self, PyObject *alts)
{
    (void)self;
    if (!PyList_Check(alts)) {
        PyErr_SetString(PyExc_TypeError, "located_edges(alts: list)");
        return NULL;
    }
    if (!extend_names())
        return NULL;
    const Py_ssize_t n = PyList_GET_SIZE(alts);
    PyObject *out = PyList_New(n);
    if (!out)
        return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *alt = PyList_GET_ITEM(alts, i);
        double s, offset;
        PyObject *link = attr_double(alt, str_s, &s) ? locate_link(alt, s, &offset) : NULL;
        PyObject *edge = link ? PyObject_GetAttr(link, str_edge) : NULL;
        Py_XDECREF(link);
        if (!edge) {
            Py_DECREF(out);
            return NULL;
        }
        PyList_SET_ITEM(out, i, edge);
    }
    return out;
}

/* ------------------------------------------------ 8. the GNSS-only light epoch */

/*
 * matcher/online/emit.py, Emit._light_epoch without odometry: the fix near the single
 * alternative and its route ahead without a branch, the full epoch's numbers by a short path
 * (the coordinate method of §8.4.3 with no rival): the match of 5. with its hard and lost
 * gates, the epoch's state, the output. Every test that could lead elsewhere (near the
 * route, a junction ahead, the gates) is made before anything changes: None then, and the
 * full epoch runs from the same state. The operations are those of
 * tests/oracles/light_epoch.py, in its order (to the bit: tests/online/
 * test_light_epoch_oracle.py).
 *
 * light_gnss_only(state, t_ns, params) -> MatchedPosition | None (called by 9.)
 *     state: the EngineState (one alternative, a last fix); params: Emit._light_params.
 * output_gnss_only(t_ns, alts, params) -> MatchedPosition
 *     Emit._output for the coordinate method without odometry (alts: best first, neither
 *     translated nor placed by a profile).
 */

enum {
    L_HARD, L_HARD2, L_LOOKAHEAD, L_MIN_DISP, L_WINDOW, L_WEIGHT, L_DWEIGHT, L_FIT_GATE,
    L_LOST, L_SEARCH_RADIUS, L_P, L_THRESHOLD, L_U_TURNS, L_CAP, L_NET, L_LENGTHS,
    L_SUCCESSORS, L_GEOMETRY, L_PLANE, L_JUNCTION, L_MATCHED, L_METHOD, L_REVERSE, L_WAY,
    L_SIGMA_FLOOR, L_COUNT
};

static PyObject *l_alternatives, *l_last_xy, *l_s_meas, *l_s_epoch, *l_displacement,
    *l_full_epoch, *l_epochs, *l_phi_epoch, *l_phi_gyro, *l_on_two_way, *l_fix_epoch_ns,
    *l_profile, *l_segments, *l_cache, *l_get, *l_inv, *l_to_lonlat;

static int light_names(void)
{
    if (l_to_lonlat)
        return 1;
#define NAME(var, text) ((var = PyUnicode_InternFromString(text)) != NULL)
    return gate_names() && extend_names() && NAME(l_alternatives, "alternatives")
        && NAME(l_last_xy, "_last_xy") && NAME(l_s_meas, "_s_meas")
        && NAME(l_s_epoch, "_s_epoch") && NAME(l_displacement, "_displacement")
        && NAME(l_full_epoch, "_full_epoch") && NAME(l_epochs, "epochs")
        && NAME(l_phi_epoch, "_phi_epoch") && NAME(l_phi_gyro, "_phi_gyro")
        && NAME(l_on_two_way, "_on_two_way") && NAME(l_fix_epoch_ns, "_fix_epoch_ns")
        && NAME(l_profile, "profile") && NAME(l_segments, "_segments")
        && NAME(l_cache, "_cache") && NAME(l_get, "get") && NAME(l_inv, "_inv")
        && NAME(l_to_lonlat, "to_lonlat");
#undef NAME
}

static PyObject *m_fields[13];

/*
 * A MatchedPosition (a frozen slots dataclass) of its 13 field values in order: allocated
 * and filled as its generated __init__ fills it (object.__setattr__ per field, which the
 * frozen class's own __setattr__ refuses), without running that Python __init__ (the output
 * of every fix).
 */
static PyObject *new_matched(PyObject *cls, PyObject *const items[13])
{
    if (!m_fields[12]) {
        static const char *names[13] = {"t_ns", "lat", "lon", "way_id", "s_m",
                                        "along_sigma_m", "method", "p", "confidence",
                                        "decided", "edge_id", "heading_deg", "alternatives"};
        for (int q = 0; q < 13; q++)
            if (!(m_fields[q] = PyUnicode_InternFromString(names[q])))
                return NULL;
    }
    PyTypeObject *type = (PyTypeObject *)cls;
    if (!PyType_Check(cls)) {
        PyErr_SetString(PyExc_TypeError, "MatchedPosition: a class");
        return NULL;
    }
    PyObject *obj = type->tp_alloc(type, 0);
    if (!obj)
        return NULL;
    for (int q = 0; q < 13; q++)
        if (PyObject_GenericSetAttr(obj, m_fields[q], items[q]) < 0) {
            Py_DECREF(obj);
            return NULL;
        }
    return obj;
}

/* EdgeGeometryCache.route_position: (edge, offset, x, y, heading) as a new tuple */
static PyObject *geometry_route_position(PyObject *geometry, PyObject *alt, double s)
{
    for (int attempt = 0; attempt < 3; attempt++) {
        PyObject *points = PyObject_GetAttr(geometry, l_cache);
        if (!points)
            return NULL;
        PyObject *ps = PyFloat_FromDouble(s);
        PyObject *argv[3] = {points, alt, ps};
        PyObject *got = ps ? route_position(NULL, argv, 3) : NULL;
        Py_DECREF(points);
        Py_XDECREF(ps);
        if (!got || PyTuple_Check(got))
            return got;
        PyObject *filled = PyObject_CallMethodOneArg(geometry, l_get, got); /* cache.get */
        Py_DECREF(got);
        if (!filled)
            return NULL;
        Py_DECREF(filled);
    }
    PyErr_SetString(PyExc_RuntimeError, "route_position: the edge cache keeps no points");
    return NULL;
}

/*
 * An edge's sides and points into the geometry cache (EdgeGeometryCache.segments, get) for
 * gnss_match's kernel to resume (consumes ``missing``); 0 on an error, or when the same edge
 * is missing twice in a row (a cache that keeps nothing).
 */
static int fill_edge(PyObject *geometry, PyObject *missing, long *last_missing)
{
    const long edge = PyLong_AsLong(missing);
    PyObject *a1 = edge == -1 && PyErr_Occurred() ? NULL :
        PyObject_CallMethod(geometry, "segments", "O", missing);
    PyObject *a2 = a1 ? PyObject_CallMethodOneArg(geometry, l_get, missing) : NULL;
    Py_DECREF(missing);
    Py_XDECREF(a1);
    if (!a2)
        return 0;
    Py_DECREF(a2);
    if (edge == *last_missing) {
        PyErr_SetString(PyExc_RuntimeError, "gnss_match: the edge cache keeps nothing");
        return 0;
    }
    *last_missing = edge;
    return 1;
}

/* match_one of one alternative, caching the edges its kernel asks for: an ONE_ status */
static int match_cached(PyObject *geometry, PyObject *alt, const GnssFixArgs *f,
                        int evidence_too, double hard2, double lost)
{
    long last_missing = -1;
    for (;;) {
        PyObject *segs = PyObject_GetAttr(geometry, l_segments);
        PyObject *pts = segs ? PyObject_GetAttr(geometry, l_cache) : NULL;
        PyObject *missing = NULL;
        int st = ONE_ERROR;
        if (pts && PyDict_Check(segs) && PyDict_Check(pts))
            st = match_one(segs, pts, alt, f, evidence_too, hard2, lost, &missing);
        else if (pts)
            PyErr_SetString(PyExc_TypeError, "EdgeGeometryCache: dict caches");
        Py_XDECREF(segs);
        Py_XDECREF(pts);
        if (st != ONE_MISSING)
            return st;
        if (!fill_edge(geometry, missing, &last_missing))
            return ONE_ERROR;
    }
}

/* The state's fix-to-fix displacement into f (none below min_disp m); 0 on an error. */
static int read_displacement(PyObject *st, GnssFixArgs *f, double min_disp)
{
    PyObject *disp = PyObject_GetAttr(st, l_displacement);
    if (!disp)
        return 0;
    f->has_disp = disp != Py_None;
    f->disp_len = 0.0;
    int ok = 1;
    if (f->has_disp) {
        ok = PyTuple_Check(disp) && PyTuple_GET_SIZE(disp) == 2 &&
            tuple_double(disp, 0, &f->dispx) && tuple_double(disp, 1, &f->dispy) &&
            py_hypot(f->dispx, f->dispy, &f->disp_len);
        if (!ok && !PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "_displacement: a pair or None");
    }
    Py_DECREF(disp);
    if (ok && f->disp_len < min_disp)
        f->has_disp = 0;
    return ok;
}

/* st._on_two_way: the alternative's current road has both directions */
static int set_two_way(PyObject *st, PyObject *alt, PyObject *reverse)
{
    PyObject *link = PyObject_GetAttr(alt, str_link);
    PyObject *link_edge = link ? PyObject_GetAttr(link, str_edge) : NULL;
    Py_XDECREF(link);
    PyObject *rev = link_edge ? PyObject_GetItem(reverse, link_edge) : NULL;
    Py_XDECREF(link_edge);
    const int two_way = rev ? PyObject_RichCompareBool(rev, g_zero, Py_GE) : -1;
    Py_XDECREF(rev);
    return two_way >= 0 &&
        PyObject_SetAttr(st, l_on_two_way, two_way ? Py_True : Py_False) == 0;
}

/* st.epochs += 1 */
static int bump_epochs(PyObject *st)
{
    PyObject *epochs = PyObject_GetAttr(st, l_epochs);
    PyObject *more = epochs ? PyNumber_Add(epochs, g_one) : NULL;
    Py_XDECREF(epochs);
    const int ok = more && PyObject_SetAttr(st, l_epochs, more) == 0;
    Py_XDECREF(more);
    return ok;
}

/* LinearisedProjection.to_lonlat */
static int plane_lonlat(PyObject *plane, double x, double y, double *lon, double *lat)
{
    PyObject *ref = PyObject_GetAttr(plane, g_ref);
    if (!ref)
        return 0;
    if (ref != Py_None && PyTuple_Check(ref) && PyTuple_GET_SIZE(ref) == 4) {
        double r[4], inv[4], span;
        PyObject *iv = PyObject_GetAttr(plane, l_inv);
        int ok = iv && PyTuple_Check(iv) && PyTuple_GET_SIZE(iv) == 4 &&
            attr_double(plane, g_span, &span);
        for (int q = 0; ok && q < 4; q++)
            ok = tuple_double(ref, q, &r[q]) && tuple_double(iv, q, &inv[q]);
        Py_XDECREF(iv);
        if (!ok) {
            Py_DECREF(ref);
            if (!PyErr_Occurred())
                PyErr_SetString(PyExc_TypeError, "LinearisedProjection: _ref, _inv 4-tuples");
            return 0;
        }
        const double dx = x - r[2], dy = y - r[3];
        const double lo = r[0] + inv[0] * dx + inv[1] * dy, la = r[1] + inv[2] * dx + inv[3] * dy;
        if (fabs(lo - r[0]) <= span && fabs(la - r[1]) <= span) {
            Py_DECREF(ref);
            *lon = lo;
            *lat = la;
            return 1;
        }
    }
    Py_DECREF(ref);
    PyObject *px = PyFloat_FromDouble(x), *py = PyFloat_FromDouble(y), *got = NULL;
    if (px && py) {
        PyObject *argv[3] = {plane, px, py};
        got = PyObject_VectorcallMethod(l_to_lonlat, argv, 3, NULL);
    }
    Py_XDECREF(px);
    Py_XDECREF(py);
    if (!got)
        return 0;
    int ok = PyTuple_Check(got) && PyTuple_GET_SIZE(got) == 2 && tuple_double(got, 0, lon) &&
        tuple_double(got, 1, lat);
    if (!ok && !PyErr_Occurred())
        PyErr_SetString(PyExc_TypeError, "to_lonlat: a (lon, lat) tuple");
    Py_DECREF(got);
    return ok;
}

static int state_double(PyObject *st, PyObject *name, double *out)
{
    return attr_double(st, name, out);
}

/*
 * Decision._just_past_junction's first test, without the call (every output with no rival):
 * 1 where the offset on the edge is beyond max(junction_sigmas σ, junction_min_m) of the
 * decision's tuning, so not just past a junction; 0 where the method must be asked (nearer,
 * or ``fn`` not the bound method of a part with a state and its tuning); -1 on an error.
 */
static PyObject *j_state, *j_tuning, *j_sigmas, *j_min;

static int past_junction_pretest(PyObject *fn, double offset, double sigma_along)
{
    if (!j_min && !((j_state = PyUnicode_InternFromString("state"))
                    && (j_tuning = PyUnicode_InternFromString("_tuning"))
                    && (j_sigmas = PyUnicode_InternFromString("junction_sigmas"))
                    && (j_min = PyUnicode_InternFromString("junction_min_m"))))
        return -1;
    if (!PyMethod_Check(fn))
        return 0;
    PyObject *state = PyObject_GetAttr(PyMethod_GET_SELF(fn), j_state);
    PyObject *tuning = state ? PyObject_GetAttr(state, j_tuning) : NULL;
    Py_XDECREF(state);
    PyObject *ps = tuning ? PyObject_GetAttr(tuning, j_sigmas) : NULL;
    PyObject *pm = ps ? PyObject_GetAttr(tuning, j_min) : NULL;
    Py_XDECREF(tuning);
    const int floats = ps && pm && PyFloat_CheckExact(ps) && PyFloat_CheckExact(pm);
    const double sigmas = floats ? PyFloat_AS_DOUBLE(ps) : 0.0,
                 least = floats ? PyFloat_AS_DOUBLE(pm) : 0.0;
    Py_XDECREF(ps);
    Py_XDECREF(pm);
    if (!floats) {
        if (!PyErr_Occurred())
            return 0;
        PyErr_Clear(); /* (the method's own reads then fail, or do not) */
        return 0;
    }
    const double a = sigmas * sigma_along; /* max(junction_sigmas * σ, junction_min_m) */
    return offset >= (least > a ? least : a);
}

/*
 * Emit._output for the coordinate method without odometry, the best alternative neither
 * translated nor placed by a profile: its position, σ along the road, p against the rivals
 * somewhere else now, decided, confidence. ``light``: the light epoch's form (one
 * alternative, decided unless just past a junction).
 */
static PyObject *coordinate_output(PyObject *t_ns, PyObject *alts, PyObject *params, int light)
{
#define P(i) PyTuple_GET_ITEM(params, i)
    double search_radius, p_none, threshold, floor;
    if (!param(params, L_SEARCH_RADIUS, &search_radius) || !param(params, L_P, &p_none) ||
        !param(params, L_THRESHOLD, &threshold) || !param(params, L_SIGMA_FLOOR, &floor))
        return NULL;
    const Py_ssize_t n = PyList_GET_SIZE(alts);
    PyObject *best = PyList_GET_ITEM(alts, 0), *pos = NULL, *out = NULL, *located = NULL;
    double s, sigma0, offset, x, y, heading, lon, lat;
    if (!attr_double(best, str_s, &s) || !attr_double(best, str_sigma0, &sigma0))
        return NULL;
    /* no residual yet (fresh start): σ unknown, the search radius */
    const double sigma_along = isfinite(sigma0) ? (0.1 > sigma0 ? 0.1 : sigma0)
                                                : search_radius;
    if (!(pos = geometry_route_position(P(L_GEOMETRY), best, s)) ||
        !tuple_double(pos, 1, &offset) || !tuple_double(pos, 2, &x) ||
        !tuple_double(pos, 3, &y) || !tuple_double(pos, 4, &heading))
        goto done;
    PyObject *edge = PyTuple_GET_ITEM(pos, 0);
    if (!plane_lonlat(P(L_PLANE), x, y, &lon, &lat))
        goto done;
    /* a rival is an alternative somewhere else *now*: branches that share this edge and
       differ only in the junctions looked ahead are one position, not a doubt about it */
    int rivals = 0;
    double p = p_none;
    if (n > 1) {
        PyObject *rest = PyList_GetSlice(alts, 1, n);
        located = rest ? located_edges(NULL, rest) : NULL;
        if (!located) {
            Py_XDECREF(rest);
            goto done;
        }
        const double sigma_min = floor > sigma0 ? floor : sigma0; /* max(σ0, floor) */
        int have = 0;
        double low = 0.0;
        for (Py_ssize_t i = 0; i < n - 1; i++) {
            const int same = PyObject_RichCompareBool(PyList_GET_ITEM(located, i), edge,
                                                      Py_EQ);
            if (same < 0) {
                Py_DECREF(rest);
                goto done;
            }
            if (same)
                continue;
            rivals++;
            double other;
            if (!attr_double(PyList_GET_ITEM(rest, i), str_sigma0, &other)) {
                Py_DECREF(rest);
                goto done;
            }
            const double v = (other - sigma0) / sigma_min;
            if (!isfinite(v)) /* rivals without residuals yet say nothing */
                continue;
            if (!have || v < low)
                low = v;
            have = 1;
        }
        Py_DECREF(rest);
        if (have) /* min(min(ps, default=p_no_rival), p_no_rival) */
            p = p_none < low ? p_none : low;
    }
    int decided = 0;
    if (light || (!rivals && isfinite(sigma_along))) {
        const int far = past_junction_pretest(P(L_JUNCTION), offset, sigma_along);
        if (far < 0)
            goto done;
        decided = far;
    }
    if (!decided && (light || (!rivals && isfinite(sigma_along)))) {
        PyObject *ps = PyFloat_FromDouble(s), *po = PyFloat_FromDouble(offset),
                 *pg = PyFloat_FromDouble(sigma_along), *r = NULL;
        if (ps && po && pg) {
            PyObject *argv[4] = {best, ps, po, pg};
            r = PyObject_Vectorcall(P(L_JUNCTION), argv, 4, NULL);
        }
        Py_XDECREF(ps);
        Py_XDECREF(po);
        Py_XDECREF(pg);
        if (!r)
            goto done;
        const int past = PyObject_IsTrue(r);
        Py_DECREF(r);
        if (past < 0)
            goto done;
        decided = !past;
    }
    double confidence;
    if (decided) {
        const double v = 0.5 + 0.5 * p / threshold;
        confidence = v < 1.0 ? v : 1.0;
    } else {
        const double v = (0.0 > p ? 0.0 : p) / threshold;
        confidence = 0.5 * (v < 1.0 ? v : 1.0);
    }
    const double bearing = compass(heading); /* _compass_deg */
    {
        PyObject *way_item = PyObject_GetItem(P(L_WAY), edge);
        PyObject *way = way_item ? PyNumber_Long(way_item) : NULL;
        Py_XDECREF(way_item);
        PyObject *edge_int = way ? PyNumber_Long(edge) : NULL;
        PyObject *items[13] = {t_ns, PyFloat_FromDouble(lat), PyFloat_FromDouble(lon), way,
                               PyFloat_FromDouble(s), PyFloat_FromDouble(sigma_along),
                               P(L_METHOD), PyFloat_FromDouble(p),
                               PyFloat_FromDouble(confidence), decided ? Py_True : Py_False,
                               edge_int, PyFloat_FromDouble(bearing), PyLong_FromSsize_t(n)};
        int ok = 1;
        for (int q = 0; q < 13; q++)
            ok = ok && items[q] != NULL;
        out = ok ? new_matched(P(L_MATCHED), items) : NULL;
        const int own[] = {1, 2, 3, 4, 5, 7, 8, 10, 11, 12};
        for (unsigned q = 0; q < sizeof own / sizeof own[0]; q++)
            Py_XDECREF(items[own[q]]);
    }
done:
#undef P
    Py_XDECREF(pos);
    Py_XDECREF(located);
    return out;
}

static PyObject *output_gnss_only(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 3 || !PyList_Check(args[1]) || PyList_GET_SIZE(args[1]) < 1 ||
        !PyTuple_Check(args[2]) || PyTuple_GET_SIZE(args[2]) != L_COUNT) {
        PyErr_SetString(PyExc_TypeError, "output_gnss_only(t_ns, alts: list, params)");
        return NULL;
    }
    if (!light_names())
        return NULL;
    return coordinate_output(args[0], args[1], args[2], 0);
}

static PyObject *light_gnss_only(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 3 || !PyTuple_Check(args[2]) || PyTuple_GET_SIZE(args[2]) != L_COUNT) {
        PyErr_SetString(PyExc_TypeError, "light_gnss_only(state, t_ns, params)");
        return NULL;
    }
    if (!light_names())
        return NULL;
    PyObject *st = args[0], *t_ns = args[1], *params = args[2];
#define P(i) PyTuple_GET_ITEM(params, i)
    double hard, hard2, lookahead, min_disp, lost, search_radius, p, threshold;
    GnssFixArgs f;
    if (!param(params, L_HARD, &hard) || !param(params, L_HARD2, &hard2) ||
        !param(params, L_LOOKAHEAD, &lookahead) || !param(params, L_MIN_DISP, &min_disp) ||
        !param(params, L_WINDOW, &f.window) || !param(params, L_WEIGHT, &f.weight) ||
        !param(params, L_DWEIGHT, &f.dweight) || !param(params, L_FIT_GATE, &f.fit_gate) ||
        !param(params, L_LOST, &lost) || !param(params, L_SEARCH_RADIUS, &search_radius) ||
        !param(params, L_P, &p) || !param(params, L_THRESHOLD, &threshold))
        return NULL;
    PyObject *geometry = P(L_GEOMETRY);
    PyObject *out = NULL, *alts = NULL, *best = NULL, *alt = NULL, *pos = NULL,
             *grown = NULL, *s_meas_obj = NULL;
    if (!(alts = PyObject_GetAttr(st, l_alternatives)))
        return NULL;
    if (!PyList_Check(alts) || PyList_GET_SIZE(alts) != 1) {
        PyErr_SetString(PyExc_ValueError, "light_gnss_only: one alternative");
        goto done;
    }
    best = PyList_GET_ITEM(alts, 0);
    Py_INCREF(best);
    {
        PyObject *xy = PyObject_GetAttr(st, l_last_xy);
        if (!xy)
            goto done;
        const int ok = PyTuple_Check(xy) && PyTuple_GET_SIZE(xy) == 2 &&
            tuple_double(xy, 0, &f.gx) && tuple_double(xy, 1, &f.gy);
        Py_DECREF(xy);
        if (!ok) {
            if (!PyErr_Occurred())
                PyErr_SetString(PyExc_TypeError, "_last_xy: an (x, y) pair");
            goto done;
        }
    }
    double best_s, bx, by, near;
    if (!attr_double(best, str_s, &best_s) ||
        !(pos = geometry_route_position(geometry, best, best_s)) ||
        !tuple_double(pos, 2, &bx) || !tuple_double(pos, 3, &by))
        goto done;
    Py_CLEAR(pos);
    /* (_near_any_alternative's test, on the fix's plane position) */
    if (!py_hypot(f.gx - bx, f.gy - by, &near))
        goto done;
    if (!(near < 0.5 * hard)) { /* perhaps off the road: the full epoch decides */
        out = Py_None;
        Py_INCREF(out);
        goto done;
    }
    double s_epoch, start, length;
    if (!(s_meas_obj = PyObject_GetAttr(st, l_s_meas)) ||
        !state_double(st, l_s_epoch, &s_epoch))
        goto done;
    f.s_meas = PyFloat_AsDouble(s_meas_obj);
    if (f.s_meas == -1.0 && PyErr_Occurred())
        goto done;
    f.d = f.s_meas - s_epoch;
    const double reach = (0.0 > f.d ? 0.0 : f.d) + lookahead;
    {
        PyObject *link = PyObject_GetAttr(best, str_link);
        const int ok = link && attr_double(link, str_start_s, &start) &&
            attr_double(link, str_length, &length);
        Py_XDECREF(link);
        if (!ok)
            goto done;
    }
    if (start + length >= best_s + reach) {
        alt = best; /* (what extend leaves as it is) */
        Py_INCREF(alt);
    } else {
        PyObject *preach = PyFloat_FromDouble(reach);
        if (!preach)
            goto done;
        PyObject *argv[7] = {alts, preach, P(L_LENGTHS), P(L_SUCCESSORS), P(L_NET),
                             P(L_U_TURNS), P(L_CAP)};
        grown = extend(NULL, argv, 7);
        Py_DECREF(preach);
        if (!grown)
            goto done;
        if (PyList_GET_SIZE(grown) != 1) { /* a junction ahead: rivals */
            out = Py_None;
            Py_INCREF(out);
            goto done;
        }
        alt = PyList_GET_ITEM(grown, 0);
        Py_INCREF(alt);
    }
    if (!read_displacement(st, &f, min_disp))
        goto done;
    /* the full epoch's match (no lag without odometry) with its hard and lost gates,
       changing nothing when either fails */
    {
        const int matched = match_cached(geometry, alt, &f, 1, hard2, lost);
        if (matched == ONE_ERROR)
            goto done;
        if (matched == ONE_DECLINED) { /* the fix excludes the route, or lost it */
            out = Py_None;
            Py_INCREF(out);
            goto done;
        }
    }
    /* the epoch, as the full one changes the state */
    {
        PyObject *phi = PyObject_GetAttr(st, l_phi_gyro);
        PyObject *now = phi ? PyList_New(1) : NULL;
        if (now) {
            Py_INCREF(alt);
            PyList_SET_ITEM(now, 0, alt);
        }
        const int ok = now && PyObject_SetAttr(st, l_full_epoch, Py_None) == 0 &&
            PyObject_SetAttr(st, l_s_epoch, s_meas_obj) == 0 && bump_epochs(st) &&
            PyObject_SetAttr(st, l_phi_epoch, phi) == 0 &&
            PyObject_SetAttr(alt, l_profile, Py_None) == 0 &&
            PyObject_SetAttr(st, l_alternatives, now) == 0;
        Py_XDECREF(phi);
        Py_XDECREF(now);
        if (!ok || !set_two_way(st, alt, P(L_REVERSE)))
            goto done;
    }
    /* the output of the coordinate method with no rival (Emit._output) */
    {
        PyObject *one = PyList_New(1);
        if (!one)
            goto done;
        Py_INCREF(alt);
        PyList_SET_ITEM(one, 0, alt);
        PyObject *matched = coordinate_output(t_ns, one, params, 1);
        Py_DECREF(one);
        if (!matched)
            goto done;
        PyObject *epoch_ns = PyObject_GetAttr(st, l_fix_epoch_ns);
        PyObject *full = epoch_ns ? PyTuple_Pack(3, epoch_ns, s_meas_obj, matched) : NULL;
        Py_XDECREF(epoch_ns);
        if (!full || PyObject_SetAttr(st, l_full_epoch, full) < 0) {
            Py_XDECREF(full);
            Py_DECREF(matched);
            goto done;
        }
        Py_DECREF(full);
        out = matched;
    }
done:
#undef P
    Py_XDECREF(alts);
    Py_XDECREF(best);
    Py_XDECREF(alt);
    Py_XDECREF(pos);
    Py_XDECREF(grown);
    Py_XDECREF(s_meas_obj);
    return out;
}

/* ------------------------------------------------ 9. a GNSS-only fix, end to end */

/*
 * matcher/online/engine.py, OnlineMatcher._fix_gnss_only (every fix of a GNSS-only drive):
 * the gate (6.), a fix too close to the last one matched (the receiver's jitter: the last
 * full epoch stands, at this fix's time), the measured arclength and displacement, the
 * window of recent fixes (Hypotheses._remember_fix), and the light epoch (8.). The
 * operations are those of tests/oracles/gnss_fix.py, in its order (to the bit:
 * tests/online/test_gnss_fix_oracle.py).
 *
 * fix_gnss_only(state, fix, params) -> [MatchedPosition] | GatedFix | (code, a, b)
 *     the output of a still fix or a light epoch; the gated fix when it needs a full epoch;
 *     a rejection (as gate_gnss_only's) for the caller to word. params: the engine's
 *     (gate params, light params, unknown and known gyro-bias rate σ, still_m,
 *     min_displacement_m, gnss_only_revive_m, CORRECTED, light epoch on,
 *     gnss_only_min_evidence_m, gnss_only_revive_max: the full epoch's, 11.).
 * (The window of recent fixes: remember(), what Hypotheses._remember_fix was.)
 */

enum {
    F_GATE, F_LIGHT, F_UNKNOWN_RATE, F_KNOWN_RATE, F_STILL, F_MIN_DISP, F_REVIVE,
    F_CORRECTED, F_LIGHT_ON, F_EVIDENCE, F_REVIVE_MAX, F_COUNT
};

static PyObject *f_lag_m, *f_yaw_bias, *f_gate, *f_have_odometry, *f_fix,
    *f_downgraded, *f_last_t, *f_fix_count, *f_recent_fixes, *f_excluded, *f_dr_started,
    *f_matched_fields[13];

static int fix_names(void)
{
    if (f_matched_fields[12])
        return 1;
#define NAME(var, text) ((var = PyUnicode_InternFromString(text)) != NULL)
    if (!(light_names() && NAME(f_lag_m, "_lag_m") && NAME(f_yaw_bias, "yaw_bias_rad_s")
          && NAME(f_gate, "gate")
          && NAME(f_have_odometry, "_have_odometry") && NAME(f_fix, "fix")
          && NAME(f_downgraded, "_downgraded") && NAME(f_last_t, "_last_t")
          && NAME(f_fix_count, "_fix_count") && NAME(f_recent_fixes, "_recent_fixes")
          && NAME(f_excluded, "_excluded") && NAME(f_dr_started, "_dr_started")))
        return 0;
    static const char *fields[13] = {"t_ns", "lat", "lon", "way_id", "s_m", "along_sigma_m",
                                     "method", "p", "confidence", "decided", "edge_id",
                                     "heading_deg", "alternatives"};
    for (int q = 0; q < 13; q++)
        if (!NAME(f_matched_fields[q], fields[q]))
            return 0;
    return 1;
#undef NAME
}

/* the first item of a deque's first tuple item k (borrowed semantics: *out a new ref) */
static int deque_head(PyObject *dq, Py_ssize_t k, PyObject **out)
{
    *out = NULL;
    const Py_ssize_t n = PyObject_Size(dq);
    if (n < 0)
        return 0;
    if (n == 0)
        return 1;
    PyObject *first = PySequence_GetItem(dq, 0);
    if (!first)
        return 0;
    if (!PyTuple_Check(first) || PyTuple_GET_SIZE(first) <= k) {
        Py_DECREF(first);
        PyErr_SetString(PyExc_TypeError, "a deque of tuples");
        return 0;
    }
    *out = PyTuple_GET_ITEM(first, k);
    Py_INCREF(*out);
    Py_DECREF(first);
    return 1;
}

static int remember(PyObject *st, PyObject *gated, double min_disp, double revive_m)
{
    PyObject *count = PyObject_GetAttr(st, f_fix_count), *next = NULL, *disp = NULL,
             *fixes = NULL, *excluded = NULL, *s_meas = NULL, *item = NULL;
    int ok = 0;
    if (!count || !(next = PyNumber_Add(count, g_one)) ||
        PyObject_SetAttr(st, f_fix_count, next) < 0 ||
        !(disp = PyObject_GetAttr(st, l_displacement)))
        goto done;
    if (disp != Py_None) {
        double dx, dy, len;
        if (!PyTuple_Check(disp) || PyTuple_GET_SIZE(disp) != 2) {
            PyErr_SetString(PyExc_TypeError, "_displacement: a pair or None");
            goto done;
        }
        if (!tuple_double(disp, 0, &dx) || !tuple_double(disp, 1, &dy) ||
            !py_hypot(dx, dy, &len))
            goto done;
        if (len < min_disp) {
            Py_DECREF(disp);
            disp = Py_None;
            Py_INCREF(disp);
        }
    }
    if (!(fixes = PyObject_GetAttr(st, f_recent_fixes)) ||
        !(excluded = PyObject_GetAttr(st, f_excluded)) ||
        !(s_meas = PyObject_GetAttr(st, l_s_meas)))
        goto done;
    if (!(item = PyTuple_Pack(5, next, s_meas, PyTuple_GET_ITEM(gated, 1),
                              PyTuple_GET_ITEM(gated, 2), disp)))
        goto done;
    PyObject *r = PyObject_CallMethodOneArg(fixes, str_append, item);
    if (!r)
        goto done;
    Py_DECREF(r);
    const double oldest = PyFloat_AsDouble(s_meas) - revive_m;
    if (oldest == -1.0 && PyErr_Occurred())
        goto done;
    for (;;) {
        PyObject *head;
        if (!deque_head(fixes, 1, &head))
            goto done;
        if (!head)
            break;
        const double v = PyFloat_AsDouble(head);
        Py_DECREF(head);
        if (v == -1.0 && PyErr_Occurred())
            goto done;
        if (!(v < oldest))
            break;
        if (!(r = PyObject_CallMethodNoArgs(fixes, str_popleft)))
            goto done;
        Py_DECREF(r);
    }
    for (;;) {
        PyObject *first_fix, *first_excluded;
        if (!deque_head(excluded, 0, &first_excluded))
            goto done;
        if (!first_excluded)
            break;
        if (!deque_head(fixes, 0, &first_fix)) {
            Py_DECREF(first_excluded);
            goto done;
        }
        const int older = first_fix ? PyObject_RichCompareBool(first_excluded, first_fix,
                                                               Py_LT) : 0;
        Py_DECREF(first_excluded);
        Py_XDECREF(first_fix);
        if (older < 0)
            goto done;
        if (!older)
            break;
        if (!(r = PyObject_CallMethodNoArgs(excluded, str_popleft)))
            goto done;
        Py_DECREF(r);
    }
    ok = 1;
done:
    Py_XDECREF(count);
    Py_XDECREF(next);
    Py_XDECREF(disp);
    Py_XDECREF(fixes);
    Py_XDECREF(excluded);
    Py_XDECREF(s_meas);
    Py_XDECREF(item);
    return ok;
}

/* `quality in CORRECTED` of a GatedFix's receiver fix */
static int gated_corrected(PyObject *gated, PyObject *corrected)
{
    PyObject *quality = PyObject_GetAttr(PyTuple_GET_ITEM(gated, 3), g_quality);
    if (!quality)
        return -1;
    const int r = PySequence_Contains(corrected, quality);
    Py_DECREF(quality);
    return r;
}

static PyObject *fix_gnss_only(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 3 || !PyTuple_Check(args[2]) || PyTuple_GET_SIZE(args[2]) != F_COUNT) {
        PyErr_SetString(PyExc_TypeError, "fix_gnss_only(state, fix, params)");
        return NULL;
    }
    if (!fix_names())
        return NULL;
    PyObject *st = args[0], *fix = args[1], *params = args[2];
#define P(i) PyTuple_GET_ITEM(params, i)
    double still_m, min_disp, revive_m;
    if (!param(params, F_STILL, &still_m) || !param(params, F_MIN_DISP, &min_disp) ||
        !param(params, F_REVIVE, &revive_m))
        return NULL;
    PyObject *gate = NULL, *out = NULL, *previous = NULL, *gated = NULL, *last_xy = NULL,
             *full = NULL, *t = NULL;
    if (!(gate = PyObject_GetAttr(st, f_gate)) || !set_double(st, f_lag_m, 0.0))
        goto done;
    {
        PyObject *bias = PyObject_GetAttr(st, f_yaw_bias);
        if (!bias)
            goto done;
        PyObject *rate = bias == Py_None ? P(F_UNKNOWN_RATE) : P(F_KNOWN_RATE);
        Py_DECREF(bias);
        /* no odometry yet: no odometry heading whose drift the fixes' headings measure */
        if (PyObject_SetAttr(gate, g_heading_rate_sigma, rate) < 0 ||
            PyObject_SetAttr(gate, g_learn_drift, Py_False) < 0)
            goto done;
    }
    if (!(previous = PyObject_GetAttr(gate, g_last_accepted)))
        goto done;
    {
        PyObject *odo = PyObject_GetAttr(gate, f_have_odometry);
        if (!odo)
            goto done;
        const int have = PyObject_IsTrue(odo);
        Py_DECREF(odo);
        if (have < 0)
            goto done;
        if (have) { /* (the engine never gets here without odometry of its own) */
            gated = PyObject_CallMethodOneArg(gate, f_fix, fix);
            if (gated == Py_None) {
                Py_DECREF(gated);
                gated = NULL;
                out = PyList_New(0);
                goto done;
            }
        } else {
            PyObject *argv[3] = {gate, fix, P(F_GATE)};
            gated = gate_gnss_only(NULL, argv, 3);
        }
        if (!gated)
            goto done;
        if (Py_TYPE(gated) != (PyTypeObject *)PyTuple_GET_ITEM(P(F_GATE), P_GATED)) {
            out = gated; /* a rejection's code: the caller words it */
            gated = NULL;
            goto done;
        }
    }
    double x, y;
    if (!tuple_double(gated, 1, &x) || !tuple_double(gated, 2, &y) ||
        !(last_xy = PyObject_GetAttr(st, l_last_xy)))
        goto done;
    if (last_xy == Py_None) {
        if (PyObject_SetAttr(st, l_displacement, Py_None) < 0)
            goto done;
    } else {
        double lx, ly, step, s_meas;
        if (!PyTuple_Check(last_xy) || PyTuple_GET_SIZE(last_xy) != 2) {
            PyErr_SetString(PyExc_TypeError, "_last_xy: an (x, y) pair");
            goto done;
        }
        if (!tuple_double(last_xy, 0, &lx) || !tuple_double(last_xy, 1, &ly))
            goto done;
        const double dx = x - lx, dy = y - ly;
        if (!py_hypot(dx, dy, &step) || !(full = PyObject_GetAttr(st, l_full_epoch)))
            goto done;
        if (full != Py_None && step < still_m) {
            /* the receiver's jitter, not travel: the last full epoch stands, at this
               fix's time */
            if (!bump_epochs(st))
                goto done;
            if (!PyTuple_Check(full) || PyTuple_GET_SIZE(full) != 3) {
                PyErr_SetString(PyExc_TypeError, "_full_epoch: a 3-tuple");
                goto done;
            }
            PyObject *last = PyTuple_GET_ITEM(full, 2), *items[13] = {NULL};
            int ok = (items[0] = PyObject_GetAttr(fix, g_t_ns)) != NULL;
            for (int q = 1; ok && q < 13; q++)
                ok = (items[q] = PyObject_GetAttr(last, f_matched_fields[q])) != NULL;
            PyObject *moved = ok ? new_matched(PyTuple_GET_ITEM(P(F_LIGHT), L_MATCHED), items)
                                 : NULL;
            for (int q = 0; q < 13; q++)
                Py_XDECREF(items[q]);
            if (!moved)
                goto done;
            out = PyList_New(1);
            if (!out) {
                Py_DECREF(moved);
                goto done;
            }
            PyList_SET_ITEM(out, 0, moved);
            goto done;
        }
        PyObject *disp = Py_BuildValue("(dd)", dx, dy);
        const int ok = disp && PyObject_SetAttr(st, l_displacement, disp) == 0 &&
            attr_double(st, l_s_meas, &s_meas) && set_double(st, l_s_meas, s_meas + step);
        Py_XDECREF(disp);
        if (!ok)
            goto done;
    }
    {
        int downgraded = 0;
        if (previous != Py_None) {
            if (!PyTuple_Check(previous) || PyTuple_GET_SIZE(previous) != 7) {
                PyErr_SetString(PyExc_TypeError, "last_accepted: a GatedFix");
                goto done;
            }
            const int was = gated_corrected(previous, P(F_CORRECTED));
            if (was < 0)
                goto done;
            if (was) {
                const int is = gated_corrected(gated, P(F_CORRECTED));
                if (is < 0)
                    goto done;
                downgraded = !is;
            }
        }
        PyObject *xy = PyTuple_Pack(2, PyTuple_GET_ITEM(gated, 1), PyTuple_GET_ITEM(gated, 2));
        const int ok = xy && PyObject_SetAttr(st, f_downgraded,
                                              downgraded ? Py_True : Py_False) == 0 &&
            PyObject_SetAttr(st, l_last_xy, xy) == 0 &&
            PyObject_SetAttr(st, f_last_t, PyTuple_GET_ITEM(gated, 0)) == 0 &&
            (t = PyObject_GetAttr(fix, g_t_ns)) != NULL &&
            PyObject_SetAttr(st, l_fix_epoch_ns, t) == 0 &&
            remember(st, gated, min_disp, revive_m);
        Py_XDECREF(xy);
        if (!ok)
            goto done;
    }
    { /* the light epoch, where it applies (Emit._light_epoch) */
        const int on = PyObject_IsTrue(P(F_LIGHT_ON));
        PyObject *started = on > 0 ? PyObject_GetAttr(st, f_dr_started) : NULL;
        const int dr = started ? PyObject_IsTrue(started) : -1;
        Py_XDECREF(started);
        PyObject *alts = on > 0 && dr == 0 ? PyObject_GetAttr(st, l_alternatives) : NULL;
        if (on < 0 || (on && dr < 0) || (on && !dr && !alts))
            goto done;
        const int single = alts && PyList_Check(alts) && PyList_GET_SIZE(alts) == 1;
        Py_XDECREF(alts);
        if (single) {
            PyObject *argv[3] = {st, t, P(F_LIGHT)};
            PyObject *light = light_gnss_only(NULL, argv, 3);
            if (!light)
                goto done;
            if (light != Py_None) {
                out = PyList_New(1);
                if (!out) {
                    Py_DECREF(light);
                    goto done;
                }
                PyList_SET_ITEM(out, 0, light);
                goto done;
            }
            Py_DECREF(light);
        }
    }
    out = gated; /* a full epoch */
    gated = NULL;
done:
#undef P
    Py_XDECREF(gate);
    Py_XDECREF(previous);
    Py_XDECREF(gated);
    Py_XDECREF(last_xy);
    Py_XDECREF(full);
    Py_XDECREF(t);
    return out;
}

/*
 * edge_point(points, offset) -> (x, y, heading): EdgeGeometryCache.position on an edge's
 * (xs, ys, offsets), the offset clipped to the edge (section 5's edge_position).
 */
static PyObject *edge_point(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "edge_point(points, offset)");
        return NULL;
    }
    const double offset = PyFloat_AsDouble(args[1]);
    double x, y, h;
    if ((offset == -1.0 && PyErr_Occurred()) || !edge_position(args[0], offset, &x, &y, &h))
        return NULL;
    return Py_BuildValue("(ddd)", x, y, h);
}

/* ----------------------------------------------- 11. the GNSS-only full epoch */

/*
 * matcher/online/engine.py, OnlineMatcher._epoch_gnss_only: an accepted fix without
 * odometry that needs a full epoch: the routes extended (7.), the fix matched against each
 * (5.), the hard gate, the lost gate (revival or a fresh candidate set: the caller, code
 * "lost"), one per position, the decision and the output (the calls of
 * tests/oracles/gnss_fix.py, in its order): compiled where no start position was placed
 * (below: the off-road pre-test, merge_fast, decide_fast, the output of 8.), by the parts'
 * own methods otherwise (Hypotheses, Decision, Emit).
 *
 * epoch_gnss_only(state, parts, t_ns, g, params, resume) -> [MatchedPosition] | [] | tuple
 *     parts: (engine, hyp, decide, emit); params: the engine's (see fix_gnss_only, 9.);
 *     ("off_road", d, hard_gate) and ("lost", alts, hard, lost) are left to the caller;
 *     resume: None, or the revived alternatives to go on with (from one per position).
 */

static PyObject *e_init, *e_near, *e_index, *e_query, *e_size, *e_merge, *e_turn,
    *e_choose, *e_coordinate, *e_profile_decide, *e_output, *e_standing, *e_off_road,
    *e_lost, *e_cap;

static int epoch_names(void)
{
    if (e_cap)
        return 1;
#define NAME(var, text) ((var = PyUnicode_InternFromString(text)) != NULL)
    return fix_names() && NAME(e_init, "_init_alternatives")
        && NAME(e_near, "_near_any_alternative") && NAME(e_index, "index")
        && NAME(e_query, "query") && NAME(e_size, "size") && NAME(e_merge, "_merge")
        && NAME(e_turn, "_turn_consistent") && NAME(e_choose, "_choose_method")
        && NAME(e_coordinate, "_coordinate_decide")
        && NAME(e_profile_decide, "_profile_decide") && NAME(e_output, "_output")
        && NAME(e_standing, "standing") && NAME(e_off_road, "off_road")
        && NAME(e_lost, "lost") && NAME(e_cap, "_cap");
#undef NAME
}

static int list_truth(PyObject *obj)
{
    const Py_ssize_t n = PyObject_Size(obj);
    return n < 0 ? -1 : n > 0;
}

/*
 * The full epoch's steps after the gates without a call back into Python (every full epoch
 * of a GNSS-only drive): the off-road pre-test (Hypotheses._near_any_alternative) and, where
 * it fails, the spatial index's answer (EdgeIndex.query: is any road within the hard gate),
 * the turn test (none without odometry), one alternative per position (Hypotheses._merge),
 * the method (coordinates: no odometry), the decision (Decision._coordinate_decide, with
 * Hypotheses._bury) and the output (Emit._output: the coordinate form of 8.). They apply
 * while no odometry has come and no start position was placed (then the dead reckoning
 * flags the Python forms test are all false) and every σ0 is a float and not NaN, every
 * edge an int and every offset finite; otherwise (FAST_DECLINED) the parts' own methods
 * run, which are the oracles (tests/online/test_gnss_epoch_oracle.py). The operations are
 * theirs, in their order.
 */

enum { FAST_ERROR = -1, FAST_OK = 0, FAST_DECLINED = 1 };

static PyObject *x_has_can, *x_cell_m, *x_origin, *x_nx, *x_ny, *x_cell_start, *x_cell_segs,
    *x_seg;

static int fast_names(void)
{
    if (x_seg)
        return 1;
#define NAME(var, text) ((var = PyUnicode_InternFromString(text)) != NULL)
    return fix_names() && NAME(x_has_can, "_has_can") && NAME(x_cell_m, "cell_m")
        && NAME(x_origin, "origin") && NAME(x_nx, "nx") && NAME(x_ny, "ny")
        && NAME(x_cell_start, "_cell_start") && NAME(x_cell_segs, "_cell_segs")
        && NAME(x_seg, "_seg");
#undef NAME
}

/* numpy's floor_divide of two doubles (npy_divmod's quotient: Python's float // too) */
static double floor_div(double a, double b)
{
    const double mod = fmod(a, b);
    double div = (a - mod) / b;
    if (mod && ((b < 0) != (mod < 0)))
        div -= 1.0;
    if (!div)
        return copysign(0.0, a / b);
    double whole = floor(div);
    if (div - whole > 0.5)
        whole += 1.0;
    return whole;
}

/* A C-contiguous buffer of 8-byte items of the kind ('d' float64, 'i' int64): 1, 0 when not
   (no error set: the caller declines), -1 on an error. */
static int get_column_obj(PyObject *arr, Py_buffer *view, char kind)
{
    if (PyObject_GetBuffer(arr, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyErr_Clear();
        return 0;
    }
    const char *fmt = view->format ? view->format : "B";
    if (*fmt == '<' || *fmt == '=' || *fmt == '@')
        fmt++;
    const int ok = view->itemsize == 8 && fmt[1] == '\0' &&
        (kind == 'd' ? *fmt == 'd' : (*fmt == 'l' || *fmt == 'q'));
    if (!ok)
        PyBuffer_Release(view);
    return ok;
}

/* get_column_obj of the object's attribute ``name`` */
static int get_column(PyObject *obj, PyObject *name, Py_buffer *view, char kind)
{
    PyObject *arr = PyObject_GetAttr(obj, name);
    if (!arr)
        return -1;
    const int rc = get_column_obj(arr, view, kind);
    Py_DECREF(arr);
    return rc;
}

/*
 * EdgeIndex.query(x, y, radius).edge.size != 0 (the cells the query reads, each segment's
 * squared distance as its numpy operations compute it): 1 or 0, FAST_DECLINED as 2 (an
 * index of another layout, or a cell range Python's int() would refuse), -1 on an error.
 */
static int index_has_road(PyObject *index, double x, double y, double radius)
{
    double cell, ox, oy;
    Py_ssize_t nx, ny;
    PyObject *v;
    if (!attr_double(index, x_cell_m, &cell))
        return -1;
    if (!(v = PyObject_GetAttr(index, x_nx)))
        return -1;
    nx = PyLong_AsSsize_t(v);
    Py_DECREF(v);
    if (!(v = PyObject_GetAttr(index, x_ny)))
        return -1;
    ny = PyLong_AsSsize_t(v);
    Py_DECREF(v);
    if ((nx == -1 || ny == -1) && PyErr_Occurred())
        return -1;
    Py_buffer origin, starts, segs, rows;
    int got = get_column(index, x_origin, &origin, 'd');
    if (got <= 0)
        return got < 0 ? -1 : 2;
    if (origin.len != 16) {
        PyBuffer_Release(&origin);
        return 2;
    }
    ox = ((const double *)origin.buf)[0];
    oy = ((const double *)origin.buf)[1];
    PyBuffer_Release(&origin);
    const double fx0 = floor_div(x - radius - ox, cell), fx1 = floor_div(x + radius - ox, cell),
                 fy0 = floor_div(y - radius - oy, cell), fy1 = floor_div(y + radius - oy, cell);
    const double big = 4e15;
    if (!(fabs(fx0) < big && fabs(fx1) < big && fabs(fy0) < big && fabs(fy1) < big))
        return 2;
    long long ix0 = (long long)fx0, ix1 = (long long)fx1, iy0 = (long long)fy0,
              iy1 = (long long)fy1;
    if (ix0 < 0)
        ix0 = 0;
    if (ix1 > nx - 1)
        ix1 = nx - 1;
    if (iy0 < 0)
        iy0 = 0;
    if (iy1 > ny - 1)
        iy1 = ny - 1;
    if (ix0 > ix1 || iy0 > iy1)
        return 0;
    if ((got = get_column(index, x_cell_start, &starts, 'i')) <= 0)
        return got < 0 ? -1 : 2;
    if ((got = get_column(index, x_cell_segs, &segs, 'i')) <= 0) {
        PyBuffer_Release(&starts);
        return got < 0 ? -1 : 2;
    }
    if ((got = get_column(index, x_seg, &rows, 'd')) <= 0) {
        PyBuffer_Release(&starts);
        PyBuffer_Release(&segs);
        return got < 0 ? -1 : 2;
    }
    const long long *cs = starts.buf, *cell_segs = segs.buf;
    const double *seg = rows.buf, r2 = radius * radius;
    const Py_ssize_t n_starts = starts.len / 8, n_segs = segs.len / 8, n_rows = rows.len / 64;
    int found = 0, bad = rows.len % 64 != 0 || n_starts != (Py_ssize_t)nx * ny + 1;
    for (long long r = iy0 * nx; !found && !bad && r <= iy1 * nx; r += nx) {
        const long long lo = cs[r + ix0], hi = cs[r + ix1 + 1];
        if (lo < 0 || hi > n_segs) {
            bad = 1;
            break;
        }
        for (long long k = lo; k < hi; k++) {
            const long long q = cell_segs[k];
            if (q < 0 || q >= n_rows) {
                bad = 1;
                break;
            }
            const double *s = seg + 8 * q;
            double rx = x - s[0], ry = y - s[1];
            const double dx = s[2], dy = s[3];
            double t = (rx * dx + ry * dy) * s[4];
            if (t < 0.0) /* np.maximum(t, 0), np.minimum(t, 1) (NaN stays NaN) */
                t = 0.0;
            if (t > 1.0)
                t = 1.0;
            rx -= t * dx;
            ry -= t * dy;
            if (rx * rx + ry * ry <= r2) {
                found = 1;
                break;
            }
        }
    }
    PyBuffer_Release(&starts);
    PyBuffer_Release(&segs);
    PyBuffer_Release(&rows);
    return bad ? 2 : found;
}

/* Hypotheses._near_any_alternative(gx, gy, radius) of the alternatives' first: 1, 0, -1 */
static int near_best(PyObject *geometry, PyObject *best, double gx, double gy, double radius)
{
    double s, x, y, d;
    PyObject *pos = attr_double(best, str_s, &s) ? geometry_route_position(geometry, best, s)
                                                : NULL;
    const int ok = pos && tuple_double(pos, 2, &x) && tuple_double(pos, 3, &y) &&
        py_hypot(gx - x, gy - y, &d);
    Py_XDECREF(pos);
    return ok ? d < 0.5 * radius : -1;
}

typedef struct {
    PyObject *alt; /* borrowed (from the list merged) */
    long long edge;
    double offset, rank;
} MergeRow;

/* Hypotheses._merge, σ0 the rank (not dead reckoning only): *out a new list */
static int merge_fast(PyObject *alts, PyObject **out)
{
    const Py_ssize_t n = PyList_GET_SIZE(alts);
    MergeRow stack[128], *rows = n <= 128 ? stack : PyMem_Malloc(n * sizeof(MergeRow));
    if (!rows) {
        PyErr_NoMemory();
        return FAST_ERROR;
    }
    int status = FAST_ERROR;
    Py_ssize_t m = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *a = PyList_GET_ITEM(alts, i), *link = PyObject_GetAttr(a, str_link);
        PyObject *edge = link ? PyObject_GetAttr(link, str_edge) : NULL, *sig = NULL;
        double start, s;
        const int ok = edge && attr_double(link, str_start_s, &start) &&
            attr_double(a, str_s, &s) && (sig = PyObject_GetAttr(a, str_sigma0)) != NULL;
        Py_XDECREF(link);
        if (!ok) {
            Py_XDECREF(edge);
            goto done;
        }
        int overflow = 0;
        const long long e = PyLong_CheckExact(edge) ?
            PyLong_AsLongLongAndOverflow(edge, &overflow) : 0;
        const int exact = PyLong_CheckExact(edge) && !overflow && PyFloat_CheckExact(sig);
        const double rank = exact ? PyFloat_AS_DOUBLE(sig) : 0.0, v = s - start;
        Py_DECREF(edge);
        Py_DECREF(sig);
        if (e == -1 && PyErr_Occurred())
            goto done;
        if (!exact || isnan(rank) || !isfinite(v)) {
            status = FAST_DECLINED;
            goto done;
        }
        const double key = nearbyint(v); /* round(): half to even, as the FPU's default */
        Py_ssize_t j = 0;
        while (j < m && !(rows[j].edge == e && rows[j].offset == key))
            j++;
        if (j == m) {
            rows[m].alt = a;
            rows[m].edge = e;
            rows[m].offset = key;
            rows[m].rank = rank;
            m++;
        } else if (rank < rows[j].rank) { /* the better one, the first of equals */
            rows[j].alt = a;
            rows[j].rank = rank;
        }
    }
    for (Py_ssize_t i = 1; i < m; i++) { /* sorted(..., key=σ0): stable */
        const MergeRow r = rows[i];
        Py_ssize_t j = i;
        while (j > 0 && r.rank < rows[j - 1].rank) {
            rows[j] = rows[j - 1];
            j--;
        }
        rows[j] = r;
    }
    if (!(*out = PyList_New(m)))
        goto done;
    for (Py_ssize_t i = 0; i < m; i++) {
        Py_INCREF(rows[i].alt);
        PyList_SET_ITEM(*out, i, rows[i].alt);
    }
    status = FAST_OK;
done:
    if (rows != stack)
        PyMem_Free(rows);
    return status;
}

/* Hypotheses._bury(keep, the rest of alts): rivals on another edge than every one kept */
static int bury_fast(PyObject *st, PyObject *keep, PyObject *alts, Py_ssize_t most)
{
    PyObject *edges = located_edges(NULL, keep), *on = edges ? PySet_New(edges) : NULL;
    PyObject *excluded = on ? PyObject_GetAttr(st, f_excluded) : NULL;
    PyObject *count = excluded ? PyObject_GetAttr(st, f_fix_count) : NULL;
    int ok = count != NULL;
    const Py_ssize_t n = PyList_GET_SIZE(alts), k = PyList_GET_SIZE(keep);
    for (Py_ssize_t i = 0; ok && i < n; i++) {
        PyObject *a = PyList_GET_ITEM(alts, i);
        int kept = 0;
        for (Py_ssize_t j = 0; j < k && !kept; j++)
            kept = PyList_GET_ITEM(keep, j) == a;
        if (kept)
            continue;
        double s, offset;
        PyObject *link = attr_double(a, str_s, &s) ? locate_link(a, s, &offset) : NULL;
        PyObject *edge = link ? PyObject_GetAttr(link, str_edge) : NULL;
        Py_XDECREF(link);
        const int there = edge ? PySet_Contains(on, edge) : -1;
        Py_XDECREF(edge);
        if (there < 0) {
            ok = 0;
        } else if (!there) {
            PyObject *item = PyTuple_Pack(2, count, a);
            PyObject *r = item ? PyObject_CallMethodOneArg(excluded, str_append, item) : NULL;
            Py_XDECREF(item);
            ok = r != NULL;
            Py_XDECREF(r);
        }
    }
    while (ok) {
        const Py_ssize_t size = PyObject_Size(excluded);
        if (size < 0) {
            ok = 0;
        } else if (size > most) {
            PyObject *r = PyObject_CallMethodNoArgs(excluded, str_popleft);
            ok = r != NULL;
            Py_XDECREF(r);
        } else {
            break;
        }
    }
    Py_XDECREF(edges);
    Py_XDECREF(on);
    Py_XDECREF(excluded);
    Py_XDECREF(count);
    return ok;
}

/* Decision._coordinate_decide without odometry, bury on (the merged, σ0-sorted list):
   *out a new list */
static int decide_fast(PyObject *st, PyObject *alts, PyObject *light, PyObject *params,
                       PyObject **out)
{
    double best, sig_floor, threshold, evidence, revive_m;
    Py_ssize_t cap, most;
    PyObject *pcap = PyTuple_GET_ITEM(light, L_CAP), *pmost = PyTuple_GET_ITEM(params, F_REVIVE_MAX);
    if (!param(light, L_SIGMA_FLOOR, &sig_floor) || !param(light, L_THRESHOLD, &threshold) ||
        !param(params, F_EVIDENCE, &evidence) || !param(params, F_REVIVE, &revive_m) ||
        ((cap = PyLong_AsSsize_t(pcap)) == -1 && PyErr_Occurred()) ||
        ((most = PyLong_AsSsize_t(pmost)) == -1 && PyErr_Occurred()) ||
        !attr_double(PyList_GET_ITEM(alts, 0), str_sigma0, &best))
        return FAST_ERROR;
    const double sigma_min = sig_floor > best ? sig_floor : best; /* max(best, floor) */
    if (isfinite(best) && !(sigma_min != 0.0))
        return FAST_DECLINED; /* (what Python's division would refuse) */
    const Py_ssize_t n = PyList_GET_SIZE(alts);
    for (Py_ssize_t i = 0; i < n; i++)
        if (PyObject_SetAttr(PyList_GET_ITEM(alts, i), l_profile, Py_None) < 0)
            return FAST_ERROR;
    if (cap < 0)
        cap = 0;
    if (!isfinite(best)) { /* nothing measured yet: nothing to exclude */
        *out = PyList_GetSlice(alts, 0, cap);
        return *out ? FAST_OK : FAST_ERROR;
    }
    PyObject *keep = PyList_New(0);
    if (!keep)
        return FAST_ERROR;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *a = PyList_GET_ITEM(alts, i);
        double ev, s0;
        if (!attr_double(a, str_evidence_m, &ev) || !attr_double(a, str_sigma0, &s0)) {
            Py_DECREF(keep);
            return FAST_ERROR;
        }
        /* alternatives without residuals yet (σ0 = ∞) have no evidence against them */
        if ((ev < evidence || !(s0 < INFINITY) || (s0 - best) / sigma_min < threshold) &&
            PyList_Append(keep, a) < 0) {
            Py_DECREF(keep);
            return FAST_ERROR;
        }
    }
    if (PyList_GET_SIZE(keep) < n && revive_m > 0.0 && !bury_fast(st, keep, alts, most)) {
        Py_DECREF(keep);
        return FAST_ERROR;
    }
    *out = PyList_GetSlice(keep, 0, cap);
    Py_DECREF(keep);
    return *out ? FAST_OK : FAST_ERROR;
}

/* 1 when the state is the one the compiled steps apply to (no odometry, no start
   positions placed), 0 when not, -1 on an error */
static int plain_gnss_only(PyObject *st)
{
    PyObject *can = PyObject_GetAttr(st, x_has_can);
    if (!can)
        return -1;
    const int has_can = PyObject_IsTrue(can);
    Py_DECREF(can);
    if (has_can)
        return has_can < 0 ? -1 : 0;
    PyObject *started = PyObject_GetAttr(st, f_dr_started);
    if (!started)
        return -1;
    const int dr = PyObject_IsTrue(started);
    Py_DECREF(started);
    return dr < 0 ? -1 : !dr;
}

static PyObject *epoch_gnss_only(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 6 || !PyTuple_Check(args[1]) || PyTuple_GET_SIZE(args[1]) != 4 ||
        !PyTuple_Check(args[3]) || PyTuple_GET_SIZE(args[3]) != 7 ||
        !PyTuple_Check(args[4]) || PyTuple_GET_SIZE(args[4]) != F_COUNT ||
        (args[5] != Py_None && !PyList_Check(args[5]))) {
        PyErr_SetString(PyExc_TypeError, "epoch_gnss_only(state, parts, t_ns, g, params, "
                        "resume)");
        return NULL;
    }
    if (!epoch_names() || !fast_names())
        return NULL;
    PyObject *st = args[0], *hyp = PyTuple_GET_ITEM(args[1], 1),
             *decide = PyTuple_GET_ITEM(args[1], 2), *emit = PyTuple_GET_ITEM(args[1], 3),
             *t_ns = args[2], *g = args[3], *light = PyTuple_GET_ITEM(args[4], F_LIGHT);
    const int plain = plain_gnss_only(st); /* the compiled steps apply (see above) */
    if (plain < 0)
        return NULL;
#define P(i) PyTuple_GET_ITEM(light, i)
    double hard, hard2, lost, lookahead, min_disp, s_epoch;
    GnssFixArgs f;
    if (!param(light, L_HARD, &hard) || !param(light, L_HARD2, &hard2) ||
        !param(light, L_LOST, &lost) || !param(light, L_LOOKAHEAD, &lookahead) ||
        !param(light, L_MIN_DISP, &min_disp) || !param(light, L_WINDOW, &f.window) ||
        !param(light, L_WEIGHT, &f.weight) || !param(light, L_DWEIGHT, &f.dweight) ||
        !param(light, L_FIT_GATE, &f.fit_gate) || !tuple_double(g, 1, &f.gx) ||
        !tuple_double(g, 2, &f.gy))
        return NULL;
    PyObject *out = NULL, *alts = NULL, *s_meas_obj = NULL, *kept = NULL, *method = NULL,
             *tmp = NULL;
    int compiled = 0; /* the decision was the compiled one (see above) */
    if (args[5] != Py_None) { /* the revived alternatives: on from one per position */
        kept = args[5];
        Py_INCREF(kept);
        goto merge;
    }
    if (PyObject_SetAttr(st, l_full_epoch, Py_None) < 0 ||
        !(alts = PyObject_GetAttr(st, l_alternatives)))
        goto done;
    int any = list_truth(alts);
    if (any < 0)
        goto done;
    if (!any) {
        Py_CLEAR(alts);
        if (!(tmp = PyObject_CallMethodOneArg(hyp, e_init, g)))
            goto done;
        Py_CLEAR(tmp);
        if (!(tmp = PyObject_GetAttr(st, l_s_meas)) ||
            PyObject_SetAttr(st, l_s_epoch, tmp) < 0)
            goto done;
        Py_CLEAR(tmp);
        if (!(alts = PyObject_GetAttr(st, l_alternatives)) || (any = list_truth(alts)) < 0)
            goto done;
        if (!any) {
            out = PyList_New(0);
            goto done;
        }
    }
    if (!(s_meas_obj = PyObject_GetAttr(st, l_s_meas)) ||
        !attr_double(st, l_s_epoch, &s_epoch))
        goto done;
    f.s_meas = PyFloat_AsDouble(s_meas_obj);
    if (f.s_meas == -1.0 && PyErr_Occurred())
        goto done;
    f.d = f.s_meas - s_epoch;
    if (PyObject_SetAttr(st, l_s_epoch, s_meas_obj) < 0 || !bump_epochs(st))
        goto done;
    { /* off the road network: the caller holds the alternatives */
        const int is_near = PyList_Check(alts) ?
            near_best(P(L_GEOMETRY), PyList_GET_ITEM(alts, 0), f.gx, f.gy, hard) : -2;
        PyObject *near = is_near == -2 ? PyObject_CallMethod(hyp, "_near_any_alternative",
                                                            "ddO", f.gx, f.gy, P(L_HARD))
                                       : NULL;
        const int near_py = near ? PyObject_IsTrue(near) : -1;
        Py_XDECREF(near);
        if (is_near == -1 || (is_near == -2 && near_py < 0))
            goto done;
        if (!(is_near == -2 ? near_py : is_near)) {
            PyObject *net = P(L_NET), *index = PyObject_GetAttr(net, e_index);
            int none = -1;
            const int road = index ? index_has_road(index, f.gx, f.gy, hard) : -1;
            if (road == 0 || road == 1) {
                none = !road;
            } else if (road == 2) { /* the index's own query */
                PyObject *hits = PyObject_CallMethod(index, "query", "ddO", f.gx, f.gy,
                                                     P(L_HARD));
                PyObject *edge = hits ? PyObject_GetAttr(hits, str_edge) : NULL;
                Py_XDECREF(hits);
                PyObject *size = edge ? PyObject_GetAttr(edge, e_size) : NULL;
                Py_XDECREF(edge);
                if (size) {
                    none = PyObject_RichCompareBool(size, g_zero, Py_EQ);
                    Py_DECREF(size);
                }
            }
            Py_XDECREF(index);
            if (none < 0)
                goto done;
            if (none) {
                out = Py_BuildValue("(OdO)", e_off_road, f.d, P(L_HARD));
                goto done;
            }
        }
    }
    {
        PyObject *preach = PyFloat_FromDouble((0.0 > f.d ? 0.0 : f.d) + lookahead);
        /* (st._cap: max_alternatives unless dead reckoning only) */
        PyObject *cap = !preach ? NULL : plain ? Py_NewRef(P(L_CAP))
                                               : PyObject_GetAttr(st, e_cap);
        if (cap) {
            PyObject *argv[7] = {alts, preach, P(L_LENGTHS), P(L_SUCCESSORS), P(L_NET),
                                 P(L_U_TURNS), cap};
            tmp = extend(NULL, argv, 7);
        }
        Py_XDECREF(preach);
        Py_XDECREF(cap);
        if (!tmp)
            goto done;
        Py_SETREF(alts, tmp);
        tmp = NULL;
    }
    {
        if (!read_displacement(st, &f, min_disp))
            goto done;
        PyObject *phi = PyObject_GetAttr(st, l_phi_gyro);
        const int ok = phi && PyObject_SetAttr(st, l_phi_epoch, phi) == 0;
        Py_XDECREF(phi);
        if (!ok)
            goto done;
    }
    /* the fix against every alternative; a fix this far from a route excludes it at once */
    if (!(kept = PyList_New(0)))
        goto done;
    double low = INFINITY;
    int have_low = 0;
    for (Py_ssize_t i = 0; i < PyList_GET_SIZE(alts); i++)
        if (match_cached(P(L_GEOMETRY), PyList_GET_ITEM(alts, i), &f, 1, INFINITY, INFINITY)
            == ONE_ERROR)
            goto done;
    for (Py_ssize_t i = 0; i < PyList_GET_SIZE(alts); i++) {
        PyObject *alt = PyList_GET_ITEM(alts, i), *last;
        PyObject *res = PyObject_GetAttr(alt, str_residuals);
        if (!res)
            goto done;
        const Py_ssize_t n = PyObject_Size(res);
        last = n > 0 ? PySequence_GetItem(res, n - 1) : NULL;
        Py_DECREF(res);
        double r2, sigma0;
        if (!last || !PyTuple_Check(last) || PyTuple_GET_SIZE(last) != 2 ||
            !tuple_double(last, 1, &r2)) {
            Py_XDECREF(last);
            if (!PyErr_Occurred())
                PyErr_SetString(PyExc_TypeError, "residuals: (s, r2) pairs");
            goto done;
        }
        Py_DECREF(last);
        if (!(r2 <= hard2))
            continue;
        if (PyList_Append(kept, alt) < 0 || !attr_double(alt, str_sigma0, &sigma0))
            goto done;
        if (!have_low || sigma0 < low) /* min([a.sigma0 for a in alts]) */
            low = sigma0;
        have_low = 1;
    }
    if (!PyList_GET_SIZE(kept) || low > lost) { /* revival or a fresh candidate set */
        out = Py_BuildValue("(OOOO)", e_lost, kept, P(L_HARD), P(L_LOST));
        goto done;
    }
merge:
    if (plain) { /* the compiled steps (see above), where they apply */
        PyObject *merged = NULL, *decided = NULL;
        int fast = !PyList_GET_SIZE(kept) ? FAST_DECLINED : merge_fast(kept, &merged);
        if (fast == FAST_OK) { /* (declined: nothing has changed, the Python forms run) */
            fast = decide_fast(st, merged, light, args[4], &decided);
            Py_DECREF(merged);
        }
        if (fast == FAST_ERROR)
            goto done;
        if (fast == FAST_OK) {
            Py_SETREF(kept, decided);
            method = Py_NewRef(P(L_METHOD)); /* "coordinates" */
            compiled = 1;
            goto decided;
        }
    }
    {
        PyObject *turned = PyObject_CallMethodOneArg(hyp, e_turn, kept);
        PyObject *merged = turned ? PyObject_CallMethodOneArg(hyp, e_merge, turned) : NULL;
        Py_XDECREF(turned);
        if (!merged)
            goto done;
        Py_SETREF(kept, merged);
        const int some = list_truth(kept);
        if (some < 0)
            goto done;
        if (!some) {
            out = PyList_New(0);
            goto done;
        }
    }
    if (!PyList_Check(kept)) {
        PyErr_SetString(PyExc_TypeError, "_merge: a list");
        goto done;
    }
    if (!(method = PyObject_CallMethodOneArg(decide, e_choose, PyList_GET_ITEM(kept, 0))))
        goto done;
    {
        const int profile = PyUnicode_Check(method) &&
            (PyUnicode_CompareWithASCIIString(method, "heading") == 0 ||
             PyUnicode_CompareWithASCIIString(method, "curvature") == 0);
        PyObject *decided = profile ?
            PyObject_CallMethodObjArgs(decide, e_profile_decide, kept, method, NULL) :
            PyObject_CallMethodOneArg(decide, e_coordinate, kept);
        if (!decided)
            goto done;
        Py_SETREF(kept, decided);
    }
decided:
    if (!PyList_Check(kept) || !PyList_GET_SIZE(kept)) {
        PyErr_SetString(PyExc_TypeError, "the decision: a non-empty list");
        goto done;
    }
    if (PyObject_SetAttr(st, l_alternatives, kept) < 0)
        goto done;
    if (!set_two_way(st, PyList_GET_ITEM(kept, 0), P(L_REVERSE)))
        goto done;
    {
        PyObject *matched = NULL;
        if (compiled) { /* Emit._output's coordinate form, where it applies */
            PyObject *offset = PyObject_GetAttr(PyList_GET_ITEM(kept, 0), str_fit_offset);
            if (!offset)
                goto done;
            compiled = offset == Py_None; /* (the decision has reset every profile) */
            Py_DECREF(offset);
        }
        if (compiled) {
            matched = coordinate_output(t_ns, kept, light, 0);
        } else {
            PyObject *standing = PyTuple_GET_ITEM(g, 4);
            PyObject *kw = PyTuple_Pack(1, e_standing);
            PyObject *argv[5] = {emit, t_ns, kept, method, standing};
            matched = kw ? PyObject_VectorcallMethod(e_output, argv, 4, kw) : NULL;
            Py_XDECREF(kw);
        }
        if (!matched)
            goto done;
        PyObject *epoch_ns = PyObject_GetAttr(st, l_fix_epoch_ns);
        PyObject *now = epoch_ns ? PyObject_GetAttr(st, l_s_meas) : NULL;
        PyObject *full = now ? PyTuple_Pack(3, epoch_ns, now, matched) : NULL;
        Py_XDECREF(epoch_ns);
        Py_XDECREF(now);
        if (!full || PyObject_SetAttr(st, l_full_epoch, full) < 0 ||
            !(out = PyList_New(1))) {
            Py_XDECREF(full);
            Py_DECREF(matched);
            goto done;
        }
        Py_DECREF(full);
        PyList_SET_ITEM(out, 0, matched);
    }
done:
#undef P
    Py_XDECREF(alts);
    Py_XDECREF(s_meas_obj);
    Py_XDECREF(kept);
    Py_XDECREF(method);
    Py_XDECREF(tmp);
    return out;
}

/*
 * The compiled steps of the full epoch one by one (their oracle test calls them on
 * constructed alternatives and places; the epoch above calls the C functions):
 * merge_gnss_only(alts) -> list | None, decide_gnss_only(state, alts, params) -> list | None
 * (None: declined, nothing changed), index_has_road(index, x, y, radius) -> bool | None.
 */
static PyObject *fast_result(int status, PyObject *got)
{
    if (status == FAST_ERROR)
        return NULL;
    if (status == FAST_DECLINED)
        Py_RETURN_NONE;
    return got;
}

static PyObject *merge_gnss_only(PyObject *self, PyObject *alts)
{
    (void)self;
    if (!PyList_Check(alts) || !fast_names()) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "merge_gnss_only(alts: list)");
        return NULL;
    }
    PyObject *got = NULL;
    const int status = merge_fast(alts, &got);
    return fast_result(status, got);
}

static PyObject *decide_gnss_only(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 3 || !PyList_Check(args[1]) || !PyList_GET_SIZE(args[1]) ||
        !PyTuple_Check(args[2]) || PyTuple_GET_SIZE(args[2]) != F_COUNT ||
        !PyTuple_Check(PyTuple_GET_ITEM(args[2], F_LIGHT)) ||
        PyTuple_GET_SIZE(PyTuple_GET_ITEM(args[2], F_LIGHT)) != L_COUNT) {
        PyErr_SetString(PyExc_TypeError, "decide_gnss_only(state, alts: non-empty list, "
                        "params)");
        return NULL;
    }
    if (!fast_names())
        return NULL;
    PyObject *got = NULL;
    const int status = decide_fast(args[0], args[1], PyTuple_GET_ITEM(args[2], F_LIGHT),
                                   args[2], &got);
    return fast_result(status, got);
}

static PyObject *index_road(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    double x, y, radius;
    if (nargs != 4 || !as_double(args[1], &x) || !as_double(args[2], &y) ||
        !as_double(args[3], &radius)) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "index_has_road(index, x, y, radius)");
        return NULL;
    }
    if (!fast_names())
        return NULL;
    const int got = index_has_road(args[0], x, y, radius);
    if (got < 0)
        return NULL;
    if (got == 2)
        Py_RETURN_NONE;
    return PyBool_FromLong(got);
}

/* ------------------------------------------------------ 10. an edge's sides */

/*
 * matcher/online/alternatives.py, EdgeGeometryCache.segments: an edge's sides of positive
 * length as (offset at start, length, length², x, y, dx, dy, heading), what a projection
 * needs (5. and 4.), made once per edge an engine reaches (a tenth of a GNSS-only drive's
 * matching time in Python: each track reaches a few hundred edges for the first time).
 * The operations are those of tests/oracles/alternatives.py, in its order.
 *
 * edge_sides(xs, ys, offsets) -> list of 8-tuples
 */

static PyObject *edge_sides(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 3 || !PyList_Check(args[0]) || !PyList_Check(args[1]) ||
        !PyList_Check(args[2]) || PyList_GET_SIZE(args[0]) != PyList_GET_SIZE(args[2]) ||
        PyList_GET_SIZE(args[1]) != PyList_GET_SIZE(args[2])) {
        PyErr_SetString(PyExc_TypeError, "edge_sides(xs, ys, offsets): lists of one length");
        return NULL;
    }
    PyObject *xs = args[0], *ys = args[1], *oo = args[2];
    const Py_ssize_t n = PyList_GET_SIZE(oo);
    PyObject *out = PyList_New(0);
    if (!out)
        return NULL;
    double o0 = 0.0, x0 = 0.0, y0 = 0.0;
    if (n && (!list_double(oo, 0, &o0) || !list_double(xs, 0, &x0) || !list_double(ys, 0, &y0)))
        goto fail;
    for (Py_ssize_t k = 0; k + 1 < n; k++) {
        double o1, x1, y1;
        if (!list_double(oo, k + 1, &o1) || !list_double(xs, k + 1, &x1) ||
            !list_double(ys, k + 1, &y1))
            goto fail;
        const double seg = o1 - o0;
        if (seg > 0) {
            const double dx = x1 - x0, dy = y1 - y0;
            PyObject *row = Py_BuildValue("(dddddddd)", o0, seg, seg * seg, x0, y0, dx, dy,
                                          atan2(dy, dx));
            if (!row || PyList_Append(out, row) < 0) {
                Py_XDECREF(row);
                goto fail;
            }
            Py_DECREF(row);
        }
        o0 = o1;
        x0 = x1;
        y0 = y1;
    }
    return out;
fail:
    Py_DECREF(out);
    return NULL;
}

/* ----------------------------- 12. an edge's points and successors, on first touch */


/*
 * matcher/online/alternatives.py, EdgeGeometryCache.get: an edge's polyline and the arclength
 * of each of its points as lists of Python floats (what the projections and positions of 4.,
 * 5., 7. and 8. read), straight from the network's arrays: the edge's first touch (a few
 * hundred per track), where the numpy slices, the transpose and three tolist calls cost
 * more than the rest of it. The values are the arrays' own (RoadNetwork.edge_geometry and
 * edge_point_offsets of the edge, tolist()).
 *
 * edge_points(geometry_xy, geometry_start, point_s, e) -> (xs, ys, offsets) | None
 *     geometry_xy (n, 2) float64, geometry_start int64, point_s float64, all C-contiguous;
 *     None where e is not an int in range or an array is of another layout (the numpy form
 *     then runs).
 */

static PyObject *edge_points(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "edge_points(geometry_xy, geometry_start, point_s, e)");
        return NULL;
    }
    if (!PyLong_CheckExact(args[3]))
        Py_RETURN_NONE;
    int overflow = 0;
    const long long e = PyLong_AsLongLongAndOverflow(args[3], &overflow);
    if (e == -1 && PyErr_Occurred())
        return NULL;
    Py_buffer xy, starts, offsets;
    int got = get_column_obj(args[0], &xy, 'd');
    if (got <= 0)
        return got < 0 ? NULL : Py_NewRef(Py_None);
    if ((got = get_column_obj(args[1], &starts, 'i')) <= 0) {
        PyBuffer_Release(&xy);
        return got < 0 ? NULL : Py_NewRef(Py_None);
    }
    if ((got = get_column_obj(args[2], &offsets, 'd')) <= 0) {
        PyBuffer_Release(&xy);
        PyBuffer_Release(&starts);
        return got < 0 ? NULL : Py_NewRef(Py_None);
    }
    PyObject *out = NULL;
    const Py_ssize_t n_edges = starts.len / 8 - 1, n_pts = offsets.len / 8;
    const long long *gs = starts.buf;
    const double *pts = xy.buf, *oo = offsets.buf;
    if (overflow || e < 0 || e >= n_edges || xy.len != 16 * n_pts || gs[e] < 0 ||
        gs[e + 1] < gs[e] || gs[e + 1] > n_pts) {
        out = Py_NewRef(Py_None);
        goto done;
    }
    const Py_ssize_t lo = gs[e], k = gs[e + 1] - gs[e];
    PyObject *xs = PyList_New(k), *ys = PyList_New(k), *os = PyList_New(k);
    int ok = xs && ys && os;
    for (Py_ssize_t i = 0; ok && i < k; i++) {
        PyObject *a = PyFloat_FromDouble(pts[2 * (lo + i)]),
                 *b = PyFloat_FromDouble(pts[2 * (lo + i) + 1]),
                 *c = PyFloat_FromDouble(oo[lo + i]);
        ok = a && b && c;
        if (!ok) {
            Py_XDECREF(a);
            Py_XDECREF(b);
            Py_XDECREF(c);
            break;
        }
        PyList_SET_ITEM(xs, i, a);
        PyList_SET_ITEM(ys, i, b);
        PyList_SET_ITEM(os, i, c);
    }
    if (ok)
        out = PyTuple_Pack(3, xs, ys, os);
    Py_XDECREF(xs);
    Py_XDECREF(ys);
    Py_XDECREF(os);
done:
    PyBuffer_Release(&xy);
    PyBuffer_Release(&starts);
    PyBuffer_Release(&offsets);
    return out;
}

/*
 * RoadNetwork.successors(e, u_turn) (matcher/roadmap/network.py), the edges one may drive
 * onto at the end of edge e, on its first call for an edge (extend, 7.: a few hundred per
 * track, where the Python form's numpy scalar reads were a tenth of the matching): its
 * memo (net._successor_cache) read and filled as it does, the out edges of e's end node in
 * the order of the network's out-edge table, the reverse edge left out unless a U-turn is
 * wanted (asked for, a dead end, or only it allowed) and allowed, the turn restrictions as
 * TurnRestrictions.allows tests them. Where the network's arrays are of another layout, or
 * its restrictions not a set and a dict, the Python method runs (net_successors: a new
 * reference, NULL on an error). Its oracle: tests/online/test_gnss_epoch_oracle.py, every
 * edge of Kubicka and OSM maps, with and without U-turns.
 */

static PyObject *s_reverse, *s_to, *s_out_start, *s_out_edges, *s_restrictions, *s_banned,
    *s_only, *s_cache, *s_kw;

/* TurnRestrictions.allows(f, t): 1, 0, -1 on an error */
static int restriction_allows(PyObject *banned, PyObject *only, long long f, long long t)
{
    if (banned) {
        PyObject *key = Py_BuildValue("(LL)", f, t);
        const int in = key ? PySequence_Contains(banned, key) : -1;
        Py_XDECREF(key);
        if (in)
            return in < 0 ? -1 : 0;
    }
    if (!only)
        return 1;
    PyObject *pf = PyLong_FromLongLong(f);
    PyObject *allowed = pf ? PyDict_GetItemWithError(only, pf) : NULL; /* borrowed */
    Py_XDECREF(pf);
    if (!allowed)
        return PyErr_Occurred() ? -1 : 1;
    if (allowed == Py_None) /* (.get(...) is None: no only-restriction) */
        return 1;
    PyObject *pt = PyLong_FromLongLong(t);
    const int in = pt ? PySequence_Contains(allowed, pt) : -1;
    Py_XDECREF(pt);
    return in;
}

/* the successors computed from the arrays: a new list, Py_None (declined), NULL (error) */
static PyObject *successors_c(PyObject *net, long long e, int u_turn)
{
    PyObject *restr = PyObject_GetAttr(net, s_restrictions);
    PyObject *banned = restr ? PyObject_GetAttr(restr, s_banned) : NULL;
    PyObject *only = banned ? PyObject_GetAttr(restr, s_only) : NULL, *out = NULL;
    Py_XDECREF(restr);
    if (!only) {
        Py_XDECREF(banned);
        return NULL;
    }
    Py_buffer b[4];
    int held = 0, got = 1;
    PyObject *const names[4] = {s_reverse, s_to, s_out_start, s_out_edges};
    const int any_banned = PyObject_IsTrue(banned), any_only = PyObject_IsTrue(only);
    if (any_banned < 0 || any_only < 0)
        goto done;
    if (!PyAnySet_Check(banned) || (any_only && !PyDict_Check(only))) {
        out = Py_NewRef(Py_None);
        goto done;
    }
    for (; held < 4; held++)
        if ((got = get_column(net, names[held], &b[held], 'i')) <= 0)
            break;
    if (got <= 0) {
        out = got < 0 ? NULL : Py_NewRef(Py_None);
        goto done;
    }
    const long long *reverse = b[0].buf, *to = b[1].buf, *starts = b[2].buf,
                    *outs = b[3].buf;
    const Py_ssize_t n_edges = b[0].len / 8, n_nodes = b[2].len / 8 - 1,
                     n_outs = b[3].len / 8;
    if (e < 0 || e >= n_edges || b[1].len / 8 != n_edges || to[e] < 0 || to[e] >= n_nodes ||
        starts[to[e]] < 0 || starts[to[e] + 1] > n_outs || starts[to[e]] > starts[to[e] + 1]) {
        out = Py_NewRef(Py_None);
        goto done;
    }
    const long long rev = reverse[e], lo = starts[to[e]], hi = starts[to[e] + 1];
    PyObject *bset = any_banned ? banned : NULL, *odict = any_only ? only : NULL;
    if (!(out = PyList_New(0)))
        goto done;
    int onward = 0, has_rev = 0;
    for (long long k = lo; k < hi; k++) {
        const long long o = outs[k];
        if (o == rev) {
            has_rev = 1;
            continue;
        }
        onward = 1;
        const int ok = restriction_allows(bset, odict, e, o);
        PyObject *po = ok > 0 ? PyLong_FromLongLong(o) : NULL;
        if (ok < 0 || (ok > 0 && (!po || PyList_Append(out, po) < 0))) {
            Py_XDECREF(po);
            Py_CLEAR(out);
            goto done;
        }
        Py_XDECREF(po);
    }
    if (has_rev) {
        int wanted = u_turn || !onward;
        if (!wanted && odict) { /* only_u_turn: the reverse edge in e's only-set */
            PyObject *pe = PyLong_FromLongLong(e);
            PyObject *allowed = pe ? PyDict_GetItemWithError(odict, pe) : NULL;
            Py_XDECREF(pe);
            if (!allowed && PyErr_Occurred()) {
                Py_CLEAR(out);
                goto done;
            }
            if (allowed && allowed != Py_None) {
                PyObject *pr = PyLong_FromLongLong(rev);
                wanted = pr ? PySequence_Contains(allowed, pr) : -1;
                Py_XDECREF(pr);
                if (wanted < 0) {
                    Py_CLEAR(out);
                    goto done;
                }
            }
        }
        const int ok = wanted ? restriction_allows(bset, odict, e, rev) : 0;
        PyObject *pr = ok > 0 ? PyLong_FromLongLong(rev) : NULL;
        if (ok < 0 || (ok > 0 && (!pr || PyList_Append(out, pr) < 0))) {
            Py_XDECREF(pr);
            Py_CLEAR(out);
            goto done;
        }
        Py_XDECREF(pr);
    }
done:
    for (int q = 0; q < held; q++)
        PyBuffer_Release(&b[q]);
    Py_DECREF(banned);
    Py_DECREF(only);
    return out;
}

/* net.successors(edge, u_turn=u_turns): a new reference, NULL on an error */
static PyObject *net_successors(PyObject *net, PyObject *edge, PyObject *u_turns)
{
    if (!s_kw) {
#define NAME(var, text) ((var = PyUnicode_InternFromString(text)) != NULL)
        if (!(NAME(s_reverse, "edge_reverse") && NAME(s_to, "edge_to")
              && NAME(s_out_start, "_out_start") && NAME(s_out_edges, "_out_edges")
              && NAME(s_restrictions, "restrictions") && NAME(s_banned, "banned")
              && NAME(s_only, "only") && NAME(s_cache, "_successor_cache")
              && (s_kw = Py_BuildValue("(s)", "u_turn")) != NULL))
            return NULL;
#undef NAME
    }
    const int u = PyObject_IsTrue(u_turns);
    if (u < 0)
        return NULL;
    PyObject *memo = PyLong_CheckExact(edge) ? PyObject_GetAttr(net, s_cache) : NULL;
    if (!memo || !PyDict_Check(memo)) {
        Py_XDECREF(memo);
        PyErr_Clear();
        goto python;
    }
    int overflow = 0;
    const long long e = PyLong_AsLongLongAndOverflow(edge, &overflow);
    PyObject *key = overflow || (e == -1 && PyErr_Occurred()) ? NULL :
        Py_BuildValue("(LO)", e, u ? Py_True : Py_False);
    if (!key) {
        Py_DECREF(memo);
        if (PyErr_Occurred())
            return NULL;
        goto python;
    }
    PyObject *got = PyDict_GetItemWithError(memo, key); /* borrowed */
    if ((got && got != Py_None) || PyErr_Occurred()) { /* the memo's (`is not None`) */
        Py_XINCREF(got);
        Py_DECREF(key);
        Py_DECREF(memo);
        return PyErr_Occurred() ? NULL : got;
    }
    PyObject *made = successors_c(net, e, u);
    if (made && made != Py_None && PyDict_SetItem(memo, key, made) < 0)
        Py_CLEAR(made);
    Py_DECREF(key);
    Py_DECREF(memo);
    if (made != Py_None)
        return made;
    Py_DECREF(made);
python:;
    PyObject *argv[3] = {net, edge, u_turns};
    return PyObject_VectorcallMethod(str_successors, argv, 2, s_kw);
}

/* net_successors(net, edge, u_turn) -> list: RoadNetwork.successors (its oracle test's) */
static PyObject *net_successors_py(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "net_successors(net, edge, u_turn)");
        return NULL;
    }
    return extend_names() ? net_successors(args[0], args[1], args[2]) : NULL;
}

/* -------------------------------------------- 13. the branch test's heading misfit */

/*
 * The raw measured heading's misfit to routes over a stretch behind the car:
 * matcher/online/decision.py, Decision._misfits_of_sliced (the branch test of a start without
 * GNSS asks it of dozens of rivals an epoch, where a dozen numpy calls on a hundred samples
 * each cost more than the arithmetic). Its numpy form: tests/oracles/branch.py.
 *
 * branch_misfits(routes, s, phi_pre, back_pre, phi_post, back_post, w, slacks, atan2)
 *     -> list of floats
 *
 * One misfit per route over the same stretch (the rivals compared over it and the best):
 * routes[j] = (heading, starts), heading[k] the route's side k's heading and starts[k] the
 * route arclength where it starts; the route heading at q is heading[clip(searchsorted(starts,
 * q, "right") - 1)]; s[j] the alternative's arclength. The offset b = atan2(Σ sin d / n, Σ cos
 * d / n), d = phi_pre - the route heading at s - back_pre, atan2 the callable given (numpy's,
 * called once on the lists of all routes' means: the numpy form's, whose vector atan2 is not
 * libm's to the bit, and elementwise the same as on one); the misfit Σ (w·e)·e after, e the
 * least over the slacks of |((phi_post - b) - h) + π mod 2π - π|, h the route heading at (s -
 * back_post) + slack. The sums are np.add.reduce's (0.0 plus numpy's pairwise sum), sin and
 * cos libm's (numpy's float64 loops on this build), mod numpy's remainder (fmod, moved to the
 * divisor's sign), the least numpy's minimum (NaN wins): the numpy form's bits.
 */

/* np.add.reduce of a contiguous float64 array: numpy's pairwise sum, from 0.0 */
static double pairwise_sum(const double *a, Py_ssize_t n)
{
    if (n < 8) {
        double res = 0.0;
        for (Py_ssize_t i = 0; i < n; i++)
            res += a[i];
        return res;
    }
    if (n <= 128) {
        double r[8];
        for (int j = 0; j < 8; j++)
            r[j] = a[j];
        Py_ssize_t i;
        for (i = 8; i < n - (n % 8); i += 8)
            for (int j = 0; j < 8; j++)
                r[j] += a[i + j];
        double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++)
            res += a[i];
        return res;
    }
    Py_ssize_t n2 = n / 2;
    n2 -= n2 % 8;
    return pairwise_sum(a, n2) + pairwise_sum(a + n2, n - n2);
}

/* np.remainder(a, b) for float64, b > 0: fmod moved to the divisor's sign (npy_divmod);
 * fmod is exact, so |a| < b needs no call (a, a + b below zero, +0.0 for either zero) */
static inline double np_remainder(double a, double b)
{
    if (a < b && a > -b)
        return a > 0 ? a : a < 0 ? a + b : 0.0;
    double mod = fmod(a, b);
    if (!b)
        return mod;
    if (mod) {
        if ((b < 0) != (mod < 0))
            mod += b;
    }
    else
        mod = copysign(0.0, b);
    return mod;
}

/* heading[clip(searchsorted(starts, q, side="right") - 1, 0, n - 1)], starts sorted (as
 * searchsorted needs): *at is searchsorted's index, walked there from the last one (the
 * samples of a stretch come in order, so a step or two each; -1: searched) */
static inline double side_heading(const double *heading, const double *starts, Py_ssize_t n,
                                  double q, Py_ssize_t *at)
{
    Py_ssize_t lo = *at;
    if (lo < 0) { /* the first: searched */
        Py_ssize_t hi = n;
        lo = 0;
        while (lo < hi) {
            const Py_ssize_t mid = lo + ((hi - lo) >> 1);
            if (q < starts[mid])
                hi = mid;
            else
                lo = mid + 1;
        }
    }
    while (lo < n && !(q < starts[lo]))
        lo++;
    while (lo > 0 && q < starts[lo - 1])
        lo--;
    *at = lo;
    return heading[lo > 0 ? lo - 1 : 0];
}

/* A route's (heading, starts) arrays (a 2-tuple of float64 buffers) into v[0..1]: 1 with both
 * held, 0 with an error set */
static int route_sides(PyObject *route, Py_buffer v[2])
{
    if (!PyTuple_Check(route) || PyTuple_GET_SIZE(route) != 2) {
        PyErr_SetString(PyExc_TypeError, "routes: (heading, starts) arrays each");
        return 0;
    }
    array_arg arg[2] = {{PyTuple_GET_ITEM(route, 0), "heading", 0, 0},
                        {PyTuple_GET_ITEM(route, 1), "starts", 0, 0}};
    if (!get_arrays(arg, v, 2, -1))
        return 0;
    if (v[0].len == 0) {
        release_arrays(v, 2);
        PyErr_SetString(PyExc_ValueError, "branch_misfits: a route without sides");
        return 0;
    }
    return 1;
}

static PyObject *branch_misfits(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 9 || !PyList_Check(args[0]) || !PyList_Check(args[1]) ||
        PyList_GET_SIZE(args[0]) != PyList_GET_SIZE(args[1])) {
        PyErr_SetString(PyExc_TypeError, "branch_misfits(routes: list, s: list as long, phi_pre, "
                                         "back_pre, phi_post, back_post, w, slacks, atan2)");
        return NULL;
    }
    const Py_ssize_t count = PyList_GET_SIZE(args[0]);
    Py_buffer v[6], r[2];
    array_arg pre[2] = {{args[2], "phi_pre", 0, 0}, {args[3], "back_pre", 0, 0}};
    array_arg post[3] = {{args[4], "phi_post", 0, 0}, {args[5], "back_post", 0, 0},
                         {args[6], "w", 0, 0}};
    array_arg slack[1] = {{args[7], "slacks", 0, 0}};
    if (!get_arrays(pre, v, 2, -1))
        return NULL;
    if (!get_arrays(post, v + 2, 3, -1)) {
        release_arrays(v, 2);
        return NULL;
    }
    if (!get_arrays(slack, v + 5, 1, -1)) {
        release_arrays(v, 5);
        return NULL;
    }
    const Py_ssize_t n_pre = v[0].len / 8, n_post = v[2].len / 8, n_slack = v[5].len / 8;
    if (n_pre == 0 || n_slack == 0) {
        release_arrays(v, 6);
        PyErr_SetString(PyExc_ValueError, "branch_misfits: an empty stretch or slacks");
        return NULL;
    }
    const double *phi_pre = v[0].buf, *back_pre = v[1].buf, *phi_post = v[2].buf,
                 *back_post = v[3].buf, *w = v[4].buf, *slacks = v[5].buf;
    /* per route: s, its first side index; then the samples' sines, cosines, terms; the
     * slacks' side indices */
    double *work = PyMem_Malloc(sizeof(double) * (size_t)(count + 2 * n_pre + n_post) +
                                sizeof(Py_ssize_t) * (size_t)(count + n_slack));
    PyObject *ys = PyList_New(count), *xs = PyList_New(count), *bs = NULL, *out = NULL;
    Py_buffer vb = {0};
    int have_b = 0;
    if (!work || !ys || !xs) {
        if (!work)
            PyErr_NoMemory();
        goto done;
    }
    double *ss = work, *sines = work + count, *cosines = sines + n_pre,
           *terms = cosines + n_pre;
    Py_ssize_t *firsts = (Py_ssize_t *)(terms + n_post), *ats = firsts + count;
    const double size = (double)n_pre;
    for (Py_ssize_t j = 0; j < count; j++) {
        if (!as_double(PyList_GET_ITEM(args[1], j), &ss[j]) ||
            !route_sides(PyList_GET_ITEM(args[0], j), r))
            goto done;
        const double *heading = r[0].buf, *starts = r[1].buf, s = ss[j];
        const Py_ssize_t n = r[0].len / 8;
        Py_ssize_t at = -1;
        for (Py_ssize_t i = 0; i < n_pre; i++) {
            const double d = phi_pre[i] - side_heading(heading, starts, n, s - back_pre[i], &at);
            sines[i] = sin(d);
            cosines[i] = cos(d);
        }
        firsts[j] = at;
        release_arrays(r, 2);
        PyObject *y = PyFloat_FromDouble((0.0 + pairwise_sum(sines, n_pre)) / size);
        PyObject *x = y ? PyFloat_FromDouble((0.0 + pairwise_sum(cosines, n_pre)) / size) : NULL;
        if (!x) {
            Py_XDECREF(y);
            goto done;
        }
        PyList_SET_ITEM(ys, j, y);
        PyList_SET_ITEM(xs, j, x);
    }
    bs = PyObject_CallFunctionObjArgs(args[8], ys, xs, NULL);
    if (!bs || !get_doubles(bs, &vb, count, 0, "atan2's result"))
        goto done;
    have_b = 1;
    const double *b = vb.buf;
    out = PyList_New(count);
    if (!out)
        goto done;
    const double two_pi = 2 * M_PI;
    for (Py_ssize_t j = 0; j < count; j++) {
        if (!route_sides(PyList_GET_ITEM(args[0], j), r)) {
            Py_CLEAR(out);
            goto done;
        }
        const double *heading = r[0].buf, *starts = r[1].buf, s = ss[j];
        const Py_ssize_t n = r[0].len / 8;
        for (Py_ssize_t k = 0; k < n_slack; k++)
            ats[k] = firsts[j];
        for (Py_ssize_t i = 0; i < n_post; i++) {
            const double measured = phi_post[i] - b[j], q = s - back_post[i];
            double least = 0.0;
            for (Py_ssize_t k = 0; k < n_slack; k++) {
                const double h = side_heading(heading, starts, n, q + slacks[k], &ats[k]);
                const double e = fabs(np_remainder((measured - h) + M_PI, two_pi) - M_PI);
                if (k == 0 || !(least <= e || isnan(least)))
                    least = e;
            }
            terms[i] = (w[i] * least) * least;
        }
        release_arrays(r, 2);
        PyObject *total = PyFloat_FromDouble(0.0 + pairwise_sum(terms, n_post));
        if (!total) {
            Py_CLEAR(out);
            goto done;
        }
        PyList_SET_ITEM(out, j, total);
    }
done:
    if (have_b)
        PyBuffer_Release(&vb);
    Py_XDECREF(bs);
    Py_XDECREF(ys);
    Py_XDECREF(xs);
    PyMem_Free(work);
    release_arrays(v, 6);
    return out;
}

/* ------------------------------------------ 14. the turn test near an alternative */

/*
 * matcher/online/hypotheses.py, Hypotheses._turns_like_near through
 * EdgeGeometryCache.turns_like: whether the alternative's route turned by ``turned`` (rad)
 * over the last ``base`` metres, within ``limit``, at its position or a slack off it (and,
 * with a dead-reckoned heading, points its way within ``max_mismatch``). A start without GNSS
 * asks it of hundreds of start positions at each of its first epochs. Its Python form: that
 * method's loop, kept as tests/oracles/turns.py (to the bit: tests/online/test_turn_oracle.py).
 *
 * turns_like(headings, alt, base, turned, dr_heading, slacks, limit, max_mismatch)
 *     -> bool | edge
 *
 * headings: dict edge -> (offsets, side headings) lists (EdgeGeometryCache._headings);
 * dr_heading a float or None; slacks a tuple of floats. An edge (int) when its headings are
 * not in the dict (the caller fills it and asks again). An infinite turn raises ValueError
 * as math.remainder does (a NaN one fails the test, as there); malformed headings raise.
 */

/* EdgeGeometryCache.heading from an edge's (offsets, headings) lists of floats into *h: 1,
 * 0 with an error set where they are not that */
static int side_of_edge(PyObject *hit, double offset, double *h)
{
    PyObject *oo, *hs;
    if (!PyTuple_Check(hit) || PyTuple_GET_SIZE(hit) != 2 ||
        !PyList_Check(oo = PyTuple_GET_ITEM(hit, 0)) ||
        !PyList_Check(hs = PyTuple_GET_ITEM(hit, 1)) || PyList_GET_SIZE(oo) < 2 ||
        PyList_GET_SIZE(hs) < PyList_GET_SIZE(oo) - 1) {
        PyErr_SetString(PyExc_TypeError, "headings: (offsets, side headings) lists per edge, "
                                         "at least two offsets");
        return 0;
    }
    const Py_ssize_t n = PyList_GET_SIZE(oo);
    double last;
    if (!list_double(oo, n - 1, &last))
        return 0;
    if (0.0 > offset) /* min(max(offset, 0.0), oo[-1]) */
        offset = 0.0;
    if (last < offset)
        offset = last;
    Py_ssize_t lo = 1, hi = n - 1; /* bisect_left(oo, offset, 1, len(oo) - 1) */
    while (lo < hi) {
        const Py_ssize_t mid = (lo + hi) / 2;
        double v;
        if (!list_double(oo, mid, &v))
            return 0;
        if (v < offset)
            lo = mid + 1;
        else
            hi = mid;
    }
    return list_double(hs, lo - 1, h);
}

/* math.remainder(x, y) for finite y > 0: C's remainder (both the exact IEEE remainder),
 * with math's ValueError for an infinite x; 0 with it set */
static inline int py_remainder(double x, double y, double *out)
{
    if (isinf(x)) {
        PyErr_SetString(PyExc_ValueError, "math domain error");
        return 0;
    }
    *out = remainder(x, y);
    return 1;
}

/* The edge (a new reference) and offset of route arclength s of the alternative
 * (Alternative.locate: locate_link of 7.); NULL on an error */
static PyObject *located_edge(PyObject *alt, double s, double *offset)
{
    PyObject *link = locate_link(alt, s, offset);
    PyObject *edge = link ? PyObject_GetAttr(link, str_edge) : NULL;
    Py_XDECREF(link);
    return edge;
}

static PyObject *turns_like(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 8 || !PyDict_Check(args[0]) || !PyTuple_Check(args[5])) {
        PyErr_SetString(PyExc_TypeError, "turns_like(headings: dict, alt, base, turned, "
                                         "dr_heading, slacks: tuple, limit, max_mismatch)");
        return NULL;
    }
    double base, turned, dr = 0.0, limit, mismatch, s_alt;
    const int has_dr = args[4] != Py_None;
    if (!as_double(args[2], &base) || !as_double(args[3], &turned) ||
        (has_dr && !as_double(args[4], &dr)) || !as_double(args[6], &limit) ||
        !as_double(args[7], &mismatch) || !gnss_names() ||
        !attr_double(args[1], str_s, &s_alt))
        return NULL;
    const double tau = 2 * M_PI;
    PyObject *result = Py_False, *edge = NULL;
    for (Py_ssize_t k = 0; k < PyTuple_GET_SIZE(args[5]); k++) {
        double slack, off1, off0, h1, h0;
        if (!as_double(PyTuple_GET_ITEM(args[5], k), &slack))
            return NULL;
        const double s = s_alt + slack;
        if (!(edge = located_edge(args[1], s, &off1)))
            return NULL;
        PyObject *hit = PyDict_GetItemWithError(args[0], edge); /* borrowed */
        if (!hit)
            goto missing;
        Py_CLEAR(edge);
        if (!side_of_edge(hit, off1, &h1))
            return NULL;
        /* (the far end of the base: the Python form walks on from the near end's link, a
         * link the walk from the route's end passes, or from the end again) */
        if (!(edge = located_edge(args[1], s - base, &off0)))
            return NULL;
        if (!(hit = PyDict_GetItemWithError(args[0], edge)))
            goto missing;
        Py_CLEAR(edge);
        if (!side_of_edge(hit, off0, &h0))
            return NULL;
        double miss, wrong;
        if (!py_remainder((h1 - h0) - turned, tau, &miss))
            return NULL;
        if (!(fabs(miss) <= limit))
            continue;
        if (has_dr && !py_remainder(h1 - dr, tau, &wrong))
            return NULL;
        if (!has_dr || fabs(wrong) <= mismatch) {
            result = Py_True;
            break;
        }
    }
    return Py_NewRef(result);
missing:
    if (PyErr_Occurred()) {
        Py_DECREF(edge);
        return NULL;
    }
    return edge;
}

static PyMethodDef methods[] = { /* the contracts: the top of this file */
    {"gauss_newton", gauss_newton, METH_VARARGS, "The profile fit's Gauss-Newton loop."},
    {"odometry_loop", odometry_loop, METH_VARARGS, "The file path's per-step odometry."},
    {"local_cubic_eval", local_cubic_eval, METH_VARARGS,
     "A uniform local cubic fit at many arclengths."},
    {"profile_meets", profile_meets, METH_VARARGS,
     "Whether a profile meets a uniform local cubic fit anywhere."},
    {"project_links", project_links, METH_VARARGS,
     "The nearest point of a route's links to a fix, in a range of arclength."},
    {"gnss_match", (PyCFunction)(void (*)(void))gnss_match, METH_FASTCALL,
     "GNSS only: a fix against route alternatives, one more residual each."},
    {"gate_receiver_checks", (PyCFunction)(void (*)(void))gate_receiver_checks, METH_FASTCALL,
     "The GNSS gate: the receiver's own verdicts and the plane position."},
    {"gate_heading", (PyCFunction)(void (*)(void))gate_heading, METH_FASTCALL,
     "The GNSS gate: the fused tangent heading."},
    {"gate_jump_test", (PyCFunction)(void (*)(void))gate_jump_test, METH_FASTCALL,
     "The GNSS gate: the jump and Doppler increment tests."},
    {"compass_deg", compass_deg, METH_O, "A map-plane heading as a compass bearing."},
    {"alt_locate", (PyCFunction)(void (*)(void))alt_locate, METH_FASTCALL,
     "Where an arclength of an alternative's route is: edge and offset."},
    {"alt_add_residual", (PyCFunction)(void (*)(void))alt_add_residual, METH_FASTCALL,
     "One more residual into an alternative's window."},
    {"gate_gnss_only", (PyCFunction)(void (*)(void))gate_gnss_only, METH_FASTCALL,
     "The GNSS gate: a fix before any odometry."},
    {"alt_branch", (PyCFunction)(void (*)(void))alt_branch, METH_FASTCALL,
     "A route alternative branched onto the next edge."},
    {"extend", (PyCFunction)(void (*)(void))extend, METH_FASTCALL,
     "Branch every route alternative at the junctions ahead."},
    {"route_position", (PyCFunction)(void (*)(void))route_position, METH_FASTCALL,
     "Where an arclength of an alternative's route is, on the map plane."},
    {"located_edges", located_edges, METH_O, "The edge each alternative is on."},
    {"output_gnss_only", (PyCFunction)(void (*)(void))output_gnss_only, METH_FASTCALL,
     "The GNSS-only output of the coordinate method."},
    {"edge_point", (PyCFunction)(void (*)(void))edge_point, METH_FASTCALL,
     "A point and heading of an edge at an offset."},
    {"epoch_gnss_only", (PyCFunction)(void (*)(void))epoch_gnss_only, METH_FASTCALL,
     "The GNSS-only full epoch."},
    {"merge_gnss_only", merge_gnss_only, METH_O,
     "GNSS only: one route alternative per position (None: the Python form's to do)."},
    {"decide_gnss_only", (PyCFunction)(void (*)(void))decide_gnss_only, METH_FASTCALL,
     "GNSS only: the coordinate decision (None: the Python form's to do)."},
    {"index_has_road", (PyCFunction)(void (*)(void))index_road, METH_FASTCALL,
     "Whether a spatial index holds a road within a radius (None: the query's to say)."},
    {"net_successors", (PyCFunction)(void (*)(void))net_successors_py, METH_FASTCALL,
     "RoadNetwork.successors, compiled where the network's layout allows."},
    {"edge_points", (PyCFunction)(void (*)(void))edge_points, METH_FASTCALL,
     "An edge's points and their arclengths as lists."},
    {"edge_sides", (PyCFunction)(void (*)(void))edge_sides, METH_FASTCALL,
     "An edge's sides of positive length, as the projections need them."},
    {"fix_gnss_only", (PyCFunction)(void (*)(void))fix_gnss_only, METH_FASTCALL,
     "A GNSS-only fix, end to end (gate, still fix, light epoch)."},
    {"branch_misfits", (PyCFunction)(void (*)(void))branch_misfits, METH_FASTCALL,
     "The branch test: the measured heading's misfit to routes over a stretch."},
    {"turns_like", (PyCFunction)(void (*)(void))turns_like, METH_FASTCALL,
     "The turn test: whether a route turned as the car did, near an alternative."},
    {NULL, NULL, 0, NULL},
};

TRASSE_MODULE(_kernels, "The online matcher's compiled inner loops (see the source).", methods)
