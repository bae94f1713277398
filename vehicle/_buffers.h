/*
 * What the C extensions (vehicle/_odometer.c, matcher/online/_kernels.c) share: the argument
 * checks (one read-only or writable, C-contiguous float64 buffer of the expected length (-1:
 * any), or a TypeError naming the argument; several at once; a Python number as a double) and
 * the module definition.
 */
#ifndef TRASSE_BUFFERS_H
#define TRASSE_BUFFERS_H

#include <Python.h>
#include <string.h>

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

static inline void release_arrays(Py_buffer *views, int count)
{
    for (int i = 0; i < count; i++)
        PyBuffer_Release(&views[i]);
}

/* One argument of get_arrays: the object, its name in errors, whether it is written, and its
 * length relative to the first array's n (n + extra). */
typedef struct {
    PyObject *obj;
    const char *name;
    int writable;
    Py_ssize_t extra;
} array_arg;

/* The buffers of args[0..count) into views, each of length n + extra; n -1: the first array's
 * length, whatever it is. 1 with all held (release_arrays gives them back), or 0 with none
 * held and the error set. */
static inline int get_arrays(const array_arg *args, Py_buffer *views, int count, Py_ssize_t n)
{
    for (int i = 0; i < count; i++) {
        if (!get_doubles(args[i].obj, &views[i], n < 0 ? -1 : n + args[i].extra,
                         args[i].writable, args[i].name)) {
            release_arrays(views, i);
            return 0;
        }
        if (n < 0)
            n = views[0].len / 8;
    }
    return 1;
}

static int as_double(PyObject *obj, double *out)
{
    *out = PyFloat_AsDouble(obj);
    return !(*out == -1.0 && PyErr_Occurred());
}

/* The module NAME (a C identifier, e.g. _odometer) with its docstring and method table. */
#define TRASSE_MODULE(NAME, DOC, METHODS)                                                     \
    static struct PyModuleDef NAME##_module = {                                               \
        PyModuleDef_HEAD_INIT, #NAME, DOC, -1, METHODS, NULL, NULL, NULL, NULL,               \
    };                                                                                        \
    PyMODINIT_FUNC PyInit_##NAME(void) { return PyModule_Create(&NAME##_module); }

#endif
