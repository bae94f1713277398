/*
 * The logger's per-frame encoding, compiled: see logger/output.py, RecordingOutput.write_can_rows.
 *
 * Why by hand: every received CAN frame becomes a trasse.CanFrame protobuf inside an MCAP
 * Message record. The protobuf library needs a message object per frame (4 us here) and
 * mcap's Writer five writes per record; the Python loop that writes the same bytes by hand
 * still costs ~1.5 us a frame, a fifth of the logger's CPU per frame. Neither library has a
 * batch encoder. This is the same loop in C: the bytes are those of
 * vehicle.layout.encode_can_fields (proto3: fields in number order, zero/false/empty fields
 * omitted, base-128 varints) after the Message record header (opcode 0x05, u64 length,
 * u16 channel, u32 sequence 0, u64 log time, u64 publish time), all little endian. The tests
 * compare it with the Python loop and with protobuf's SerializeToString.
 *
 * encode_can_records(rows, channel_id, base) -> (records, index, t_min, t_max)
 *
 * rows: a list of (t_ns, arbitration_id, data, flags, dlc, source_ts_ns) tuples (flags: the
 * bits of vehicle.layout: extended 1, fd 2, brs 4, esi 8, error 16, remote 32; source_ts_ns 0
 * when absent, then the publish time is t_ns). records: the Message records back to back;
 * index: (log time, base + offset of the record) per row as little-endian u64 pairs, what an
 * MCAP Message Index record holds.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

static size_t put_varint(unsigned char *p, unsigned long long v)
{
    size_t n = 0;
    while (v > 0x7F) {
        p[n++] = (unsigned char)((v & 0x7F) | 0x80);
        v >>= 7;
    }
    p[n++] = (unsigned char)v;
    return n;
}

static void put_u64(unsigned char *p, unsigned long long v)
{
    for (int i = 0; i < 8; i++)
        p[i] = (unsigned char)(v >> (8 * i));
}

static int field_ull(PyObject *row, Py_ssize_t i, unsigned long long *out)
{
    *out = PyLong_AsUnsignedLongLong(PyTuple_GET_ITEM(row, i));
    return !(*out == (unsigned long long)-1 && PyErr_Occurred());
}

static PyObject *encode_can_records(PyObject *self, PyObject *args)
{
    PyObject *rows;
    unsigned int channel;
    unsigned long long base;
    if (!PyArg_ParseTuple(args, "O!IK", &PyList_Type, &rows, &channel, &base))
        return NULL;
    if (channel > 0xFFFF) {
        PyErr_SetString(PyExc_ValueError, "channel_id: above 65535");
        return NULL;
    }
    Py_ssize_t n = PyList_GET_SIZE(rows);
    /* an upper bound per row: 31-byte record header, five 2-byte flag fields, four tags and
       four 10-byte varints (98), plus the payload */
    size_t cap = 0;
    for (Py_ssize_t k = 0; k < n; k++) {
        PyObject *row = PyList_GET_ITEM(rows, k);
        if (!PyTuple_Check(row) || PyTuple_GET_SIZE(row) != 6 ||
            !PyBytes_Check(PyTuple_GET_ITEM(row, 2))) {
            PyErr_SetString(PyExc_TypeError,
                            "rows: (t_ns, id, data: bytes, flags, dlc, source_ts_ns) tuples");
            return NULL;
        }
        cap += 128 + (size_t)PyBytes_GET_SIZE(PyTuple_GET_ITEM(row, 2));
    }
    PyObject *records = PyBytes_FromStringAndSize(NULL, (Py_ssize_t)cap);
    PyObject *index = PyBytes_FromStringAndSize(NULL, 16 * n);
    if (!records || !index) {
        Py_XDECREF(records);
        Py_XDECREF(index);
        return NULL;
    }
    unsigned char *out = (unsigned char *)PyBytes_AS_STRING(records);
    unsigned char *idx = (unsigned char *)PyBytes_AS_STRING(index);
    size_t pos = 0;
    unsigned long long t_min = 0, t_max = 0;
    for (Py_ssize_t k = 0; k < n; k++) {
        PyObject *row = PyList_GET_ITEM(rows, k);
        unsigned long long t, id, flags, dlc, src;
        if (!field_ull(row, 0, &t) || !field_ull(row, 1, &id) || !field_ull(row, 3, &flags) ||
            !field_ull(row, 4, &dlc) || !field_ull(row, 5, &src)) {
            Py_DECREF(records);
            Py_DECREF(index);
            return NULL;
        }
        PyObject *data = PyTuple_GET_ITEM(row, 2);
        size_t len = (size_t)PyBytes_GET_SIZE(data);
        if (k == 0 || t < t_min)
            t_min = t;
        if (k == 0 || t > t_max)
            t_max = t;
        put_u64(idx + 16 * k, t);
        put_u64(idx + 16 * k + 8, base + pos);
        unsigned char *rec = out + pos;
        unsigned char *p = rec + 31; /* the protobuf starts after the record header */
        if (id) {
            *p++ = 0x08;
            p += put_varint(p, id);
        }
        if (flags & 1) {
            *p++ = 0x10;
            *p++ = 0x01;
        }
        if (dlc) {
            *p++ = 0x18;
            p += put_varint(p, dlc);
        }
        if (len) {
            *p++ = 0x22;
            p += put_varint(p, len);
            memcpy(p, PyBytes_AS_STRING(data), len);
            p += len;
        }
        static const unsigned char tags[5] = {0x28, 0x30, 0x38, 0x40, 0x48};
        for (int b = 0; b < 5; b++) {
            if (flags & (2u << b)) {
                *p++ = tags[b];
                *p++ = 0x01;
            }
        }
        if (src) {
            *p++ = 0x50;
            p += put_varint(p, src);
        }
        size_t size = (size_t)(p - rec); /* header + protobuf */
        rec[0] = 0x05;
        put_u64(rec + 1, (unsigned long long)(size - 9));
        rec[9] = (unsigned char)(channel & 0xFF);
        rec[10] = (unsigned char)(channel >> 8);
        memset(rec + 11, 0, 4);
        put_u64(rec + 15, t);
        put_u64(rec + 23, src ? src : t);
        pos += size;
    }
    if (_PyBytes_Resize(&records, (Py_ssize_t)pos) < 0) {
        Py_DECREF(index);
        return NULL;
    }
    return Py_BuildValue("(NNKK)", records, index, t_min, t_max);
}

static PyMethodDef methods[] = {
    {"encode_can_records", encode_can_records, METH_VARARGS,
     "MCAP Message records of trasse.CanFrame protobufs for rows of frames (see the source)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_canwire",
    "The logger's compiled per-frame encoding (logger.output).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__canwire(void)
{
    return PyModule_Create(&module);
}
