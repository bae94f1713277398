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
 *
 * The reader's side (replay/reader.py), for the same reason in the other direction: walking a
 * decompressed chunk record by record and decoding every CanFrame in Python costs ~3 us a
 * message, more than python-can's BLF reader spends; mcap's reader and the protobuf library
 * build two objects per message. These loops walk the records once and decode the CanFrame
 * fields straight into a frame object or into columns:
 *
 * walk_messages(data, start, stop, lo, hi, kinds, resolve, on_channel)
 *     -> (rows, entries, stopped_at, short)
 *   the message records of data[start:stop] with lo <= log time <= hi whose channel is wanted:
 *   kinds maps channel id -> None (skip) or a tuple (kind, topic, ...) (cached there by
 *   resolve(cid), which must store it); channel records are handed to on_channel(body) as
 *   they come (it may change kinds). rows: int64 (offset, end, channel id, log time, entry)
 *   per message; entry indexes the list entries, the kinds tuple the message was read with.
 *   short: message records too short to hold their header (skipped).
 * decode_frames(data, rows, entries, slow, undecodable, on_undecodable, out) -> appended
 *   (log time, topic, record) for every row, appended to the list out: an entry ("can", topic,
 *   bus) decodes the CanFrame here (slow(payload, t, bus) for anything unusual), an entry
 *   ("other", topic, fn) calls fn(payload, t). Exceptions of the types undecodable go to
 *   on_undecodable(topic, t, exc) and the message is skipped.
 * decode_columns(data, starts, ends, id, dlc, src, flags, data_start, length, unusual, data8)
 *   the CanFrame fields of the payloads data[starts[k]:ends[k]] (int64 buffers) into the given
 *   writable buffers (int64; src uint64; flags and unusual uint8; data8 8 bytes a row: the
 *   first 8 payload bytes, zero-padded).
 * decode_frame(payload, t_ns, bus) -> CanFrame or None (unusual: let the protobuf class say)
 * set_frame_type(CanFrame) once, before decoding frames.
 *
 * "Unusual" is anything proto3 allows that trasse's writer never writes (unknown fields, other
 * wire types, non-minimal tags, values beyond the field's type, truncation): the caller decodes
 * those with the generated protobuf class, so both agree on every input.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>
#include <structmember.h>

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


/* ------------------------------------------------------------------------ reading */

static unsigned long long get_u64(const unsigned char *p)
{
    unsigned long long v = 0;
    for (int i = 7; i >= 0; i--)
        v = (v << 8) | p[i];
    return v;
}

/* the fields of one trasse.CanFrame; flags as in the encoder */
typedef struct {
    unsigned long long id, dlc, src;
    Py_ssize_t data_at, length; /* offset of the payload bytes within the buffer */
    unsigned int flags;
} can_fields;

/* a base-128 varint at p (before end); 0 if truncated or longer than 64 bits */
static int get_varint(const unsigned char **pp, const unsigned char *end, unsigned long long *v)
{
    const unsigned char *p = *pp;
    unsigned long long value = 0;
    for (int shift = 0; shift < 64; shift += 7) {
        if (p >= end)
            return 0;
        unsigned char c = *p++;
        if (shift == 63 && c > 1)
            return 0;
        value |= (unsigned long long)(c & 0x7F) << shift;
        if (c < 0x80) {
            *pp = p;
            *v = value;
            return 1;
        }
    }
    return 0;
}

/* decode buf[at:end]; 1 if usual (every field one trasse writes), 0 otherwise */
static int decode_can(const unsigned char *buf, Py_ssize_t at, Py_ssize_t end, can_fields *f)
{
    const unsigned char *p = buf + at, *stop = buf + end;
    f->id = f->dlc = f->src = 0;
    f->data_at = at;
    f->length = 0;
    f->flags = 0;
    while (p < stop) {
        unsigned char tag = *p++;
        unsigned long long v;
        if (!get_varint(&p, stop, &v))
            return 0;
        switch (tag) {
        case 0x08:
            if (v > 0xFFFFFFFFull)
                return 0;
            f->id = v;
            break;
        case 0x18:
            if (v > 0xFFFFFFFFull)
                return 0;
            f->dlc = v;
            break;
        case 0x50:
            f->src = v;
            break;
        case 0x22:
            if (v > (unsigned long long)(stop - p))
                return 0;
            f->data_at = (Py_ssize_t)(p - buf);
            f->length = (Py_ssize_t)v;
            p += v;
            break;
        case 0x10: case 0x28: case 0x30: case 0x38: case 0x40: case 0x48: {
            static const unsigned char bit_of[10] = {0, 0, 1, 0, 0, 2, 4, 8, 16, 32};
            unsigned int bit = bit_of[tag >> 3];
            f->flags = v ? (f->flags | bit) : (f->flags & ~bit);
            break;
        }
        default:
            return 0;
        }
    }
    return 1;
}

static PyTypeObject *frame_type = NULL;
/* slot offsets of CanFrame's fields, in this order */
static const char *const frame_fields[12] = {
    "t_ns", "bus", "arbitration_id", "data", "is_extended", "dlc", "is_fd", "bitrate_switch",
    "error_state_indicator", "is_error_frame", "is_remote", "source_ts_ns"};
static Py_ssize_t frame_offsets[12];

static PyObject *set_frame_type(PyObject *self, PyObject *cls)
{
    if (!PyType_Check(cls)) {
        PyErr_SetString(PyExc_TypeError, "set_frame_type: a class");
        return NULL;
    }
    for (int k = 0; k < 12; k++) {
        PyObject *d = PyDict_GetItemString(((PyTypeObject *)cls)->tp_dict, frame_fields[k]);
        if (d == NULL || !Py_IS_TYPE(d, &PyMemberDescr_Type) ||
            ((PyMemberDescrObject *)d)->d_member->type != T_OBJECT_EX) {
            PyErr_Format(PyExc_TypeError, "set_frame_type: %s is not a slot", frame_fields[k]);
            return NULL;
        }
        frame_offsets[k] = ((PyMemberDescrObject *)d)->d_member->offset;
    }
    Py_XSETREF(frame_type, (PyTypeObject *)Py_NewRef(cls));
    Py_RETURN_NONE;
}

/* a new CanFrame of the fields (bus borrowed); NULL with an exception set */
static PyObject *make_frame(const unsigned char *buf, const can_fields *f,
                            unsigned long long t, PyObject *bus)
{
    if (frame_type == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "_canwire.set_frame_type was not called");
        return NULL;
    }
    PyObject *v[12];
    v[0] = PyLong_FromUnsignedLongLong(t);
    v[1] = Py_NewRef(bus);
    v[2] = PyLong_FromUnsignedLongLong(f->id);
    v[3] = PyBytes_FromStringAndSize((const char *)buf + f->data_at, f->length);
    v[4] = PyBool_FromLong(f->flags & 1);
    v[5] = f->dlc == (unsigned long long)f->length ? Py_NewRef(Py_None)
                                                    : PyLong_FromUnsignedLongLong(f->dlc);
    v[6] = PyBool_FromLong(f->flags & 2);
    v[7] = PyBool_FromLong(f->flags & 4);
    v[8] = PyBool_FromLong(f->flags & 8);
    v[9] = PyBool_FromLong(f->flags & 16);
    v[10] = PyBool_FromLong(f->flags & 32);
    v[11] = f->src ? PyLong_FromUnsignedLongLong(f->src) : Py_NewRef(Py_None);
    PyObject *obj = frame_type->tp_alloc(frame_type, 0);
    int ok = obj != NULL;
    for (int k = 0; k < 12; k++)
        ok = ok && v[k] != NULL;
    if (!ok) {
        for (int k = 0; k < 12; k++)
            Py_XDECREF(v[k]);
        Py_XDECREF(obj);
        return NULL;
    }
    for (int k = 0; k < 12; k++)
        *(PyObject **)((char *)obj + frame_offsets[k]) = v[k];
    /* a frame holds only ints, bytes, a str, bools and None: it can be part of no cycle, so
       the collector need not track it (as CPython untracks such tuples); tracked, a chunk of
       frames made the collector cost four times the decoding */
    PyObject_GC_UnTrack(obj);
    return obj;
}

static PyObject *decode_frame(PyObject *self, PyObject *args)
{
    Py_buffer payload;
    unsigned long long t;
    PyObject *bus;
    if (!PyArg_ParseTuple(args, "y*KO", &payload, &t, &bus))
        return NULL;
    can_fields f;
    PyObject *out;
    if (decode_can(payload.buf, 0, payload.len, &f))
        out = make_frame(payload.buf, &f, t, bus);
    else
        out = Py_NewRef(Py_None);
    PyBuffer_Release(&payload);
    return out;
}

static int as_u64(PyObject *o, unsigned long long *v)
{
    *v = PyLong_AsUnsignedLongLong(o);
    return !(*v == (unsigned long long)-1 && PyErr_Occurred());
}

static PyObject *walk_messages(PyObject *self, PyObject *args)
{
    Py_buffer data;
    Py_ssize_t start, stop;
    PyObject *lo_o, *hi_o, *kinds, *resolve, *on_channel;
    if (!PyArg_ParseTuple(args, "y*nnOOO!OO", &data, &start, &stop, &lo_o, &hi_o,
                          &PyDict_Type, &kinds, &resolve, &on_channel))
        return NULL;
    const unsigned char *buf = data.buf;
    unsigned long long lo, hi;
    PyObject *rows = NULL, *entries = PyList_New(0);
    PyObject *cached = NULL; /* the kinds entry of cached_cid, a strong reference */
    long cached_cid = -1;
    Py_ssize_t entry_index = -1, n = 0, cap = 1024, shorts = 0;
    long long *r = NULL;
    if (entries == NULL || !as_u64(lo_o, &lo) || !as_u64(hi_o, &hi))
        goto fail;
    if (start < 0 || stop > data.len || start > stop) {
        PyErr_SetString(PyExc_ValueError, "walk_messages: start/stop outside the data");
        goto fail;
    }
    r = PyMem_Malloc(cap * 5 * sizeof(long long));
    if (r == NULL) {
        PyErr_NoMemory();
        goto fail;
    }
    Py_ssize_t off = start;
    while (off + 9 <= stop) {
        unsigned char op = buf[off];
        unsigned long long ln = get_u64(buf + off + 1);
        if (ln > (unsigned long long)(stop - off - 9))
            break;
        Py_ssize_t end = off + 9 + (Py_ssize_t)ln;
        if (op == 0x05) {
            if (ln < 22) {
                shorts++;
                off = end;
                continue;
            }
            unsigned long long t = get_u64(buf + off + 15);
            long cid = buf[off + 9] | (buf[off + 10] << 8);
            if (t < lo || t > hi) {
                off = end;
                continue;
            }
            if (cid != cached_cid) {
                PyObject *key = PyLong_FromLong(cid);
                if (key == NULL)
                    goto fail;
                PyObject *entry = PyDict_GetItemWithError(kinds, key);
                if (entry == NULL && !PyErr_Occurred()) {
                    PyObject *got = PyObject_CallOneArg(resolve, key);
                    if (got == NULL) {
                        Py_DECREF(key);
                        goto fail;
                    }
                    Py_DECREF(got);
                    entry = PyDict_GetItemWithError(kinds, key);
                    if (entry == NULL && !PyErr_Occurred())
                        PyErr_SetString(PyExc_RuntimeError, "resolve did not store the kind");
                }
                Py_DECREF(key);
                if (entry == NULL)
                    goto fail;
                Py_XSETREF(cached, Py_NewRef(entry));
                cached_cid = cid;
                entry_index = -1;
            }
            if (cached == Py_None) {
                off = end;
                continue;
            }
            if (entry_index < 0) {
                if (PyList_Append(entries, cached) < 0)
                    goto fail;
                entry_index = PyList_GET_SIZE(entries) - 1;
            }
            if (n == cap) {
                cap *= 2;
                long long *bigger = PyMem_Realloc(r, cap * 5 * sizeof(long long));
                if (bigger == NULL) {
                    PyErr_NoMemory();
                    goto fail;
                }
                r = bigger;
            }
            long long *row = r + 5 * n++;
            row[0] = off;
            row[1] = end;
            row[2] = cid;
            row[3] = (long long)t;
            row[4] = entry_index;
        } else if (op == 0x04) {
            PyObject *body = PyBytes_FromStringAndSize((const char *)buf + off + 9,
                                                       (Py_ssize_t)ln);
            if (body == NULL)
                goto fail;
            PyObject *got = PyObject_CallOneArg(on_channel, body);
            Py_DECREF(body);
            if (got == NULL)
                goto fail;
            Py_DECREF(got);
            Py_CLEAR(cached); /* kinds may have changed */
            cached_cid = -1;
        }
        off = end;
    }
    rows = PyBytes_FromStringAndSize((const char *)r, n * 5 * (Py_ssize_t)sizeof(long long));
    PyMem_Free(r);
    Py_XDECREF(cached);
    PyBuffer_Release(&data);
    if (rows == NULL) {
        Py_DECREF(entries);
        return NULL;
    }
    return Py_BuildValue("(NNnn)", rows, entries, off, shorts);
fail:
    PyMem_Free(r);
    Py_XDECREF(cached);
    Py_XDECREF(entries);
    PyBuffer_Release(&data);
    return NULL;
}

static PyObject *decode_frames(PyObject *self, PyObject *args)
{
    Py_buffer data, rows_b;
    PyObject *entries, *slow, *undecodable, *on_undecodable, *out;
    if (!PyArg_ParseTuple(args, "y*y*O!OOOO!", &data, &rows_b, &PyList_Type, &entries, &slow,
                          &undecodable, &on_undecodable, &PyList_Type, &out))
        return NULL;
    const unsigned char *buf = data.buf;
    const long long *rows = rows_b.buf;
    Py_ssize_t n = rows_b.len / (5 * (Py_ssize_t)sizeof(long long)), appended = 0;
    Py_ssize_t n_entries = PyList_GET_SIZE(entries);
    int failed = 0;
    for (Py_ssize_t k = 0; k < n && !failed; k++) {
        const long long *row = rows + 5 * k;
        Py_ssize_t at = (Py_ssize_t)row[0] + 31, end = (Py_ssize_t)row[1];
        unsigned long long t = (unsigned long long)row[3];
        if (row[4] < 0 || row[4] >= n_entries || at > end || end > data.len) {
            PyErr_SetString(PyExc_ValueError, "decode_frames: rows do not fit the data");
            failed = 1;
            break;
        }
        PyObject *entry = PyList_GET_ITEM(entries, row[4]);
        if (!PyTuple_Check(entry) || PyTuple_GET_SIZE(entry) < 3) {
            PyErr_SetString(PyExc_TypeError, "decode_frames: entries are (kind, topic, x)");
            failed = 1;
            break;
        }
        PyObject *topic = PyTuple_GET_ITEM(entry, 1), *x = PyTuple_GET_ITEM(entry, 2);
        int is_can = PyUnicode_Check(x); /* ("can", topic, bus); else ("other", topic, fn) */
        PyObject *record = NULL;
        can_fields f;
        if (is_can && decode_can(buf, at, end, &f)) {
            record = make_frame(buf, &f, t, x);
            if (record == NULL) {
                failed = 1;
                break;
            }
        } else {
            PyObject *payload = PyBytes_FromStringAndSize((const char *)buf + at, end - at);
            PyObject *t_o = PyLong_FromUnsignedLongLong(t);
            if (payload == NULL || t_o == NULL) {
                Py_XDECREF(payload);
                Py_XDECREF(t_o);
                failed = 1;
                break;
            }
            record = is_can ? PyObject_CallFunctionObjArgs(slow, payload, t_o, x, NULL)
                            : PyObject_CallFunctionObjArgs(x, payload, t_o, NULL);
            Py_DECREF(payload);
            if (record == NULL) {
                if (!PyErr_ExceptionMatches(undecodable)) {
                    Py_DECREF(t_o);
                    failed = 1;
                    break;
                }
                PyObject *type, *value, *tb;
                PyErr_Fetch(&type, &value, &tb);
                PyErr_NormalizeException(&type, &value, &tb);
                PyObject *got = PyObject_CallFunctionObjArgs(on_undecodable, topic, t_o,
                                                             value ? value : Py_None, NULL);
                Py_XDECREF(type);
                Py_XDECREF(value);
                Py_XDECREF(tb);
                Py_DECREF(t_o);
                if (got == NULL) {
                    failed = 1;
                    break;
                }
                Py_DECREF(got);
                continue;
            }
            Py_DECREF(t_o);
        }
        PyObject *item = PyTuple_New(3);
        PyObject *t_item = PyLong_FromUnsignedLongLong(t);
        if (item == NULL || t_item == NULL) {
            Py_XDECREF(item);
            Py_XDECREF(t_item);
            Py_DECREF(record);
            failed = 1;
            break;
        }
        PyTuple_SET_ITEM(item, 0, t_item);
        PyTuple_SET_ITEM(item, 1, Py_NewRef(topic));
        PyTuple_SET_ITEM(item, 2, record);
        if (is_can && !PyObject_GC_IsTracked(record))
            PyObject_GC_UnTrack(item); /* (int, str, untracked frame): no cycle either */
        int bad = PyList_Append(out, item) < 0;
        Py_DECREF(item);
        if (bad) {
            failed = 1;
            break;
        }
        appended++;
    }
    PyBuffer_Release(&data);
    PyBuffer_Release(&rows_b);
    if (failed)
        return NULL;
    return PyLong_FromSsize_t(appended);
}

static PyObject *decode_columns(PyObject *self, PyObject *args)
{
    Py_buffer b[11];
    memset(b, 0, sizeof b);
    if (!PyArg_ParseTuple(args, "y*y*y*w*w*w*w*w*w*w*w*", &b[0], &b[1], &b[2], &b[3], &b[4],
                          &b[5], &b[6], &b[7], &b[8], &b[9], &b[10]))
        return NULL;
    const unsigned char *buf = b[0].buf;
    const long long *offs = b[1].buf, *ends = b[2].buf;
    Py_ssize_t n = b[1].len / 8;
    long long *id = b[3].buf, *dlc = b[4].buf, *start = b[7].buf, *length = b[8].buf;
    unsigned long long *src = b[5].buf;
    unsigned char *flags = b[6].buf, *unusual = b[9].buf, *data8 = b[10].buf;
    int ok = b[2].len == 8 * n && b[3].len == 8 * n && b[4].len == 8 * n &&
             b[5].len == 8 * n && b[6].len == n && b[7].len == 8 * n && b[8].len == 8 * n &&
             b[9].len == n && b[10].len == 8 * n;
    for (Py_ssize_t k = 0; ok && k < n; k++) {
        Py_ssize_t at = (Py_ssize_t)offs[k], end = (Py_ssize_t)ends[k];
        if (at < 0 || at > end || end > b[0].len) {
            ok = 0;
            break;
        }
        can_fields f;
        unusual[k] = !decode_can(buf, at, end, &f);
        id[k] = (long long)f.id;
        dlc[k] = (long long)f.dlc;
        src[k] = f.src;
        flags[k] = (unsigned char)f.flags;
        start[k] = f.data_at;
        length[k] = f.length;
        memset(data8 + 8 * k, 0, 8);
        memcpy(data8 + 8 * k, buf + f.data_at, f.length < 8 ? (size_t)f.length : 8);
    }
    for (int k = 0; k < 11; k++)
        PyBuffer_Release(&b[k]);
    if (!ok) {
        PyErr_SetString(PyExc_ValueError, "decode_columns: buffers of unequal rows or "
                                          "offsets outside the data");
        return NULL;
    }
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"encode_can_records", encode_can_records, METH_VARARGS,
     "MCAP Message records of trasse.CanFrame protobufs for rows of frames (see the source)."},
    {"walk_messages", walk_messages, METH_VARARGS, "The wanted message records of a run."},
    {"decode_frames", decode_frames, METH_VARARGS, "(log time, topic, record) of the rows."},
    {"decode_columns", decode_columns, METH_VARARGS, "CanFrame fields of messages, as columns."},
    {"decode_frame", decode_frame, METH_VARARGS, "One CanFrame payload; None if unusual."},
    {"set_frame_type", set_frame_type, METH_O, "The CanFrame class the decoders build."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_canwire",
    "The CanFrame wire format compiled: the logger's encoding, the reader's decoding.", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__canwire(void)
{
    return PyModule_Create(&module);
}
