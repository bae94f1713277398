/*
 * The udp_multicast receive loop, compiled: see logger/can_source.py, CanSource._udp_receiver.
 *
 * Why by hand: python-can's udp_multicast bus (the bench bus) sends one msgpack map per CAN
 * frame (can.interfaces.udp_multicast.utils.pack_message). Receiving it in Python costs a
 * recvmsg call, msgpack's unpackb building an 11-entry dict and the row tuple: ~5 us a frame
 * here, a third of the logger's CPU per frame. Neither python-can nor msgpack has a batch
 * receiver, and the socket module has no recvmmsg. This drains the socket with recvmmsg (many
 * datagrams a system call, the GIL released while it waits) and decodes python-can's map
 * straight into the logger's row tuples.
 *
 * The datagram format, as pack_message writes it (msgpack, use_bin_type=True): a map of these
 * eleven str keys, in any order:
 *   timestamp (float; python-can's receiver replaces it with the socket's receive time, so
 *   does this one: the row's source time is the kernel's SO_TIMESTAMPNS), arbitration_id
 *   (uint), is_extended_id, is_remote_frame, is_error_frame, is_fd, bitrate_switch,
 *   error_state_indicator (bool), channel (nil, str or int; the recorder names the bus by its
 *   spec, as python-can's receiver does not use it either), dlc (uint), data (bin).
 * A datagram accepted here also passes python-can's Message(check=True) (can/message.py,
 * Message._check): id below 2^11 (2^29 extended), dlc at most 8 (64 FD) and equal to the
 * payload length unless remote, remote frames neither error nor FD (their data dropped, as
 * Message.__init__ does), no BRS or ESI without FD. Anything else (another shape, a missing/repeated/unknown key, a value of
 * another type, a truncated datagram, a message python-can would reject) is handed to the
 * fallback callable, which decodes it with python-can itself and counts it; nothing is
 * dropped here without the caller seeing it.
 *
 * Receiver(fd, size, vlen)             size: bytes per datagram; vlen: datagrams per syscall
 * Receiver.receive(rows, limit, wait, to_host_ns, fd_allowed, fallback) -> (received, fd_skipped)
 *   appends up to `limit` rows (t_ns, arbitration_id, data, flags, dlc, source_ts_ns) to the
 *   list rows (flags: the bits of vehicle.layout: extended 1, fd 2, brs 4, esi 8, error 16,
 *   remote 32); t_ns = CLOCK_MONOTONIC + to_host_ns as each datagram is taken (the host
 *   clock of vehicle/clock.py), strictly increasing. wait: block for the first datagram (the socket's SO_RCVTIMEO
 *   bounds it), then take what is queued without waiting. received: datagrams taken (0: the
 *   wait timed out). fd_skipped: FD frames dropped because the bus is classic, as python-can
 *   does. fallback(datagram, t_ns, source_ts_ns, truncated) returns a row tuple or None
 *   (undecodable); its row is appended in arrival order.
 */
#define PY_SSIZE_T_CLEAN
#define _GNU_SOURCE
#include <Python.h>
#include <errno.h>
#include <stdint.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>

#define MAX_VLEN 256

typedef struct {
    PyObject_HEAD
    int fd;
    Py_ssize_t size, vlen;
    long long last_t; /* the last row's host time: each row's is later */
    unsigned char *data;    /* vlen * size */
    unsigned char *control; /* vlen * CONTROL */
    struct mmsghdr *msgs;
    struct iovec *iov;
} Receiver;

#define CONTROL CMSG_SPACE(sizeof(struct timespec))

/* ---------------------------------------------------------------- msgpack, the subset */

typedef struct {
    const unsigned char *p, *end;
} cursor;

/* a msgpack str; 0 if not a str or truncated */
static int get_str(cursor *c, const unsigned char **s, size_t *n)
{
    if (c->p >= c->end)
        return 0;
    unsigned char b = *c->p++;
    size_t len;
    if ((b & 0xE0) == 0xA0)
        len = b & 0x1F;
    else if (b == 0xD9) {
        if (c->p >= c->end)
            return 0;
        len = *c->p++;
    } else
        return 0;
    if (len > (size_t)(c->end - c->p))
        return 0;
    *s = c->p;
    *n = len;
    c->p += len;
    return 1;
}

static unsigned long long be(const unsigned char *p, int n)
{
    unsigned long long v = 0;
    for (int i = 0; i < n; i++)
        v = (v << 8) | p[i];
    return v;
}

/* a non-negative msgpack int; 0 if another type (negative ints included) or truncated */
static int get_uint(cursor *c, unsigned long long *v)
{
    if (c->p >= c->end)
        return 0;
    unsigned char b = *c->p++;
    if (b < 0x80) {
        *v = b;
        return 1;
    }
    int n = b == 0xCC ? 1 : b == 0xCD ? 2 : b == 0xCE ? 4 : b == 0xCF ? 8 : 0;
    if (n == 0 || (size_t)(c->end - c->p) < (size_t)n)
        return 0;
    *v = be(c->p, n);
    c->p += n;
    return 1;
}

static int get_bool(cursor *c, int *v)
{
    if (c->p >= c->end || (*c->p != 0xC2 && *c->p != 0xC3))
        return 0;
    *v = *c->p++ == 0xC3;
    return 1;
}

/* skip a number (int or float), python-can's timestamp; 0 if another type */
static int skip_number(cursor *c)
{
    if (c->p >= c->end)
        return 0;
    unsigned char b = *c->p++;
    if (b < 0x80 || b >= 0xE0)
        return 1;
    int n;
    switch (b) {
    case 0xCA: n = 4; break;
    case 0xCB: n = 8; break;
    case 0xCC: case 0xD0: n = 1; break;
    case 0xCD: case 0xD1: n = 2; break;
    case 0xCE: case 0xD2: n = 4; break;
    case 0xCF: case 0xD3: n = 8; break;
    default: return 0;
    }
    if ((size_t)(c->end - c->p) < (size_t)n)
        return 0;
    c->p += n;
    return 1;
}

/* skip python-can's channel: nil, a str or an int */
static int skip_channel(cursor *c)
{
    if (c->p >= c->end)
        return 0;
    unsigned char b = *c->p;
    if (b == 0xC0) {
        c->p++;
        return 1;
    }
    if ((b & 0xE0) == 0xA0 || b == 0xD9 || b == 0xDA) {
        if (b == 0xDA)
            return 0; /* a channel name this long: let msgpack judge it */
        const unsigned char *s;
        size_t n;
        if (!get_str(c, &s, &n))
            return 0;
        for (size_t i = 0; i < n; i++)
            if (s[i] >= 0x80)
                return 0; /* non-ASCII: let msgpack judge the UTF-8 */
        return 1;
    }
    return skip_number(c) && b != 0xCA && b != 0xCB;
}

enum {
    K_TIMESTAMP, K_ID, K_EXT, K_RTR, K_ERR, K_CHANNEL, K_DLC, K_DATA, K_FD, K_BRS, K_ESI, N_KEYS
};
static const char *const key_names[N_KEYS] = {
    "timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame",
    "channel", "dlc", "data", "is_fd", "bitrate_switch", "error_state_indicator"};

typedef struct {
    unsigned long long id, dlc;
    const unsigned char *data;
    size_t length;
    unsigned int flags;
} frame;

/* python-can's datagram at buf[0:n] into f; 1 if it is the usual shape and passes
   Message._check, 0 for the fallback */
static int decode_datagram(const unsigned char *buf, size_t n, frame *f)
{
    cursor c = {buf, buf + n};
    if (n < 1)
        return 0;
    unsigned char b = *c.p++;
    size_t entries;
    if ((b & 0xF0) == 0x80)
        entries = b & 0x0F;
    else if (b == 0xDE) {
        if (n < 3)
            return 0;
        entries = (size_t)be(c.p, 2);
        c.p += 2;
    } else
        return 0;
    unsigned int seen = 0;
    int ext = 0, rtr = 0, err = 0, fd = 0, brs = 0, esi = 0;
    for (size_t e = 0; e < entries; e++) {
        const unsigned char *k;
        size_t kn;
        if (!get_str(&c, &k, &kn))
            return 0;
        int key = -1;
        for (int i = 0; i < N_KEYS; i++) {
            if (strlen(key_names[i]) == kn && memcmp(key_names[i], k, kn) == 0) {
                key = i;
                break;
            }
        }
        if (key < 0 || seen & (1u << key))
            return 0;
        seen |= 1u << key;
        int ok;
        switch (key) {
        case K_TIMESTAMP: ok = skip_number(&c); break;
        case K_CHANNEL: ok = skip_channel(&c); break;
        case K_ID: ok = get_uint(&c, &f->id); break;
        case K_DLC: ok = get_uint(&c, &f->dlc); break;
        case K_EXT: ok = get_bool(&c, &ext); break;
        case K_RTR: ok = get_bool(&c, &rtr); break;
        case K_ERR: ok = get_bool(&c, &err); break;
        case K_FD: ok = get_bool(&c, &fd); break;
        case K_BRS: ok = get_bool(&c, &brs); break;
        case K_ESI: ok = get_bool(&c, &esi); break;
        case K_DATA: {
            ok = 0;
            if (c.p >= c.end)
                break;
            unsigned char t = *c.p++;
            int w = t == 0xC4 ? 1 : t == 0xC5 ? 2 : 0;
            if (w == 0 || c.end - c.p < w)
                break;
            size_t len = (size_t)be(c.p, w);
            c.p += w;
            if (len > (size_t)(c.end - c.p))
                break;
            f->data = c.p;
            f->length = len;
            c.p += len;
            ok = 1;
            break;
        }
        default: ok = 0;
        }
        if (!ok)
            return 0;
    }
    if (c.p != c.end || seen != (1u << N_KEYS) - 1)
        return 0;
    /* python-can's Message._check */
    if (rtr && (err || fd))
        return 0;
    if (f->id >= (ext ? 0x20000000ull : 0x800ull))
        return 0;
    if (f->dlc > (fd ? 64u : 8u))
        return 0;
    if (rtr)
        f->length = 0; /* python-can's Message drops a remote frame's data */
    else if (f->dlc != f->length)
        return 0;
    if (!fd && (brs || esi))
        return 0;
    f->flags = (unsigned)ext | (unsigned)fd << 1 | (unsigned)brs << 2 | (unsigned)esi << 3 |
               (unsigned)err << 4 | (unsigned)rtr << 5;
    return 1;
}

/* ---------------------------------------------------------------- the receiver */

static void Receiver_dealloc(Receiver *self)
{
    PyMem_Free(self->data);
    PyMem_Free(self->control);
    PyMem_Free(self->msgs);
    PyMem_Free(self->iov);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int Receiver_init(Receiver *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"fd", "size", "vlen", NULL};
    int fd;
    Py_ssize_t size, vlen;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "inn", kwlist, &fd, &size, &vlen))
        return -1;
    if (fd < 0 || size < 1 || size > 65536 || vlen < 1 || vlen > MAX_VLEN) {
        PyErr_SetString(PyExc_ValueError,
                        "Receiver: fd >= 0, 1 <= size <= 65536, 1 <= vlen <= 256");
        return -1;
    }
    if (self->data != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Receiver: already initialised");
        return -1;
    }
    self->fd = fd;
    self->size = size;
    self->vlen = vlen;
    self->data = PyMem_Malloc((size_t)(size * vlen));
    self->control = PyMem_Calloc((size_t)vlen, CONTROL);
    self->msgs = PyMem_Calloc((size_t)vlen, sizeof(struct mmsghdr));
    self->iov = PyMem_Calloc((size_t)vlen, sizeof(struct iovec));
    if (!self->data || !self->control || !self->msgs || !self->iov) {
        PyErr_NoMemory();
        return -1;
    }
    return 0;
}

/* the row tuple; NULL with an exception set */
static PyObject *make_row(PyObject *t, const frame *f, unsigned long long src)
{
    PyObject *v[6] = {Py_NewRef(t), PyLong_FromUnsignedLongLong(f->id),
                      PyBytes_FromStringAndSize((const char *)f->data, (Py_ssize_t)f->length),
                      PyLong_FromUnsignedLong(f->flags), PyLong_FromUnsignedLongLong(f->dlc),
                      PyLong_FromUnsignedLongLong(src)};
    PyObject *row = PyTuple_New(6);
    int ok = row != NULL;
    for (int i = 0; i < 6; i++)
        ok = ok && v[i] != NULL;
    if (!ok) {
        for (int i = 0; i < 6; i++)
            Py_XDECREF(v[i]);
        Py_XDECREF(row);
        return NULL;
    }
    for (int i = 0; i < 6; i++)
        PyTuple_SET_ITEM(row, i, v[i]);
    return row;
}

static unsigned long long timestamp_of(struct msghdr *h)
{
    for (struct cmsghdr *cm = CMSG_FIRSTHDR(h); cm != NULL; cm = CMSG_NXTHDR(h, cm)) {
        if (cm->cmsg_level == SOL_SOCKET && cm->cmsg_type == SCM_TIMESTAMPNS &&
            cm->cmsg_len >= CMSG_LEN(sizeof(struct timespec))) {
            struct timespec ts;
            memcpy(&ts, CMSG_DATA(cm), sizeof ts);
            return (unsigned long long)ts.tv_sec * 1000000000ull + (unsigned long long)ts.tv_nsec;
        }
    }
    return 0;
}

static PyObject *Receiver_receive(Receiver *self, PyObject *args)
{
    PyObject *rows, *fallback;
    Py_ssize_t limit;
    int wait, fd_allowed;
    long long to_host;
    if (!PyArg_ParseTuple(args, "O!npLpO", &PyList_Type, &rows, &limit, &wait, &to_host,
                          &fd_allowed, &fallback))
        return NULL;
    if (self->data == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Receiver: not initialised");
        return NULL;
    }
    Py_ssize_t received = 0, fd_skipped = 0;
    int flags = wait ? MSG_WAITFORONE : MSG_DONTWAIT;
    while (received < limit) {
        unsigned int vlen = (unsigned int)(limit - received < self->vlen ? limit - received
                                                                         : self->vlen);
        for (unsigned int k = 0; k < vlen; k++) {
            self->iov[k].iov_base = self->data + (size_t)k * (size_t)self->size;
            self->iov[k].iov_len = (size_t)self->size;
            struct msghdr *h = &self->msgs[k].msg_hdr;
            memset(h, 0, sizeof *h);
            h->msg_iov = &self->iov[k];
            h->msg_iovlen = 1;
            h->msg_control = self->control + (size_t)k * CONTROL;
            h->msg_controllen = CONTROL;
        }
        int got, saved;
        Py_BEGIN_ALLOW_THREADS
        got = recvmmsg(self->fd, self->msgs, vlen, flags, NULL);
        saved = errno;
        Py_END_ALLOW_THREADS
        if (got < 0) {
            if (saved == EAGAIN || saved == EWOULDBLOCK || saved == EINTR)
                break;
            errno = saved;
            return PyErr_SetFromErrno(PyExc_OSError);
        }
        for (int k = 0; k < got; k++) {
            /* host time as each datagram is taken, as the Python loop stamped it after each
               recvmsg; one nanosecond apart at least, so no two frames share a log time */
            struct timespec now;
            clock_gettime(CLOCK_MONOTONIC, &now);
            long long t_ns = (long long)now.tv_sec * 1000000000ll + now.tv_nsec + to_host;
            if (t_ns <= self->last_t)
                t_ns = self->last_t + 1;
            self->last_t = t_ns;
            PyObject *t = PyLong_FromLongLong(t_ns);
            if (t == NULL)
                return NULL;
            struct msghdr *h = &self->msgs[k].msg_hdr;
            const unsigned char *buf = self->iov[k].iov_base;
            size_t n = self->msgs[k].msg_len;
            unsigned long long src = timestamp_of(h);
            int truncated = (h->msg_flags & MSG_TRUNC) != 0;
            frame f;
            PyObject *row;
            if (!truncated && decode_datagram(buf, n, &f)) {
                if ((f.flags & 2) && !fd_allowed) {
                    fd_skipped++;
                    Py_DECREF(t);
                    continue;
                }
                row = make_row(t, &f, src);
            } else {
                /* the kernel wrote at most size bytes; MSG_TRUNC says the datagram was longer */
                PyObject *datagram = PyBytes_FromStringAndSize(
                    (const char *)buf, (Py_ssize_t)(n < (size_t)self->size ? n : (size_t)self->size));
                if (datagram == NULL) {
                    Py_DECREF(t);
                    return NULL;
                }
                row = PyObject_CallFunction(fallback, "OOKi", datagram, t, src, truncated);
                Py_DECREF(datagram);
                if (row == Py_None) {
                    Py_DECREF(row);
                    Py_DECREF(t);
                    continue;
                }
            }
            Py_DECREF(t);
            if (row == NULL || PyList_Append(rows, row) < 0) {
                Py_XDECREF(row);
                return NULL;
            }
            Py_DECREF(row);
        }
        received += got;
        if ((unsigned int)got < vlen)
            break; /* the queue is empty */
        flags = MSG_DONTWAIT;
    }
    return Py_BuildValue("(nn)", received, fd_skipped);
}

static PyMethodDef Receiver_methods[] = {
    {"receive", (PyCFunction)Receiver_receive, METH_VARARGS,
     "receive(rows, limit, wait, to_host_ns, fd_allowed, fallback) -> (received, fd_skipped)"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject ReceiverType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "logger._udprecv.Receiver",
    .tp_basicsize = sizeof(Receiver),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "python-can udp_multicast datagrams of one socket, received in batches.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Receiver_init,
    .tp_dealloc = (destructor)Receiver_dealloc,
    .tp_methods = Receiver_methods,
};

/* decode(datagram) -> (arbitration_id, data, flags, dlc) or None: the decoder alone, for the
   tests (the same answer as python-can on every input it accepts) */
static PyObject *decode(PyObject *self, PyObject *arg)
{
    Py_buffer b;
    if (PyObject_GetBuffer(arg, &b, PyBUF_SIMPLE) < 0)
        return NULL;
    frame f;
    PyObject *out;
    if (decode_datagram(b.buf, (size_t)b.len, &f))
        out = Py_BuildValue("(Ky#IK)", f.id, (const char *)f.data, (Py_ssize_t)f.length,
                            f.flags, f.dlc);
    else
        out = Py_NewRef(Py_None);
    PyBuffer_Release(&b);
    return out;
}

static PyMethodDef methods[] = {
    {"decode", decode, METH_O, "One datagram: (id, data, flags, dlc), None for the fallback."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_udprecv",
    "python-can's udp_multicast datagrams received in batches and decoded in C.", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__udprecv(void)
{
    if (PyType_Ready(&ReceiverType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    if (PyModule_AddObjectRef(m, "Receiver", (PyObject *)&ReceiverType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
