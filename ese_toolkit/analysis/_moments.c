/* The moments kernels of ese_toolkit.analysis._kernels: the shifted-sum update,
 * its moments (mean, M2, M3), and the in-place chunk merge (see _moments.h).
 * Kernels only: no Python objects beyond the buffers, the GIL released while
 * they run; the numpy fallbacks in kernel.py perform the same operations in
 * the same order.
 */
#include "_moments.h"

/* d = x[i] - k[i]; s[i] += d; q[i] += d * d */
#define SHIFT_LOOP(T)                                                          \
    do {                                                                       \
        const T *x = (const T *)xb.buf;                                        \
        for (Py_ssize_t i = 0; i < n; i++)                                     \
            shift_add2((double)x[i], k[i], &s[i], &q[i]);                      \
    } while (0)

/* ... and c[i] += (d * d) * d: the third-moment sum of the same shifted data */
#define SHIFT3_LOOP(T)                                                         \
    do {                                                                       \
        const T *x = (const T *)xb.buf;                                        \
        for (Py_ssize_t i = 0; i < n; i++)                                     \
            shift_add3((double)x[i], k[i], &s[i], &q[i], &c[i]);               \
    } while (0)

const char moments_shifted_add_doc[] =
             "shifted_add(x, k, s, q, itemsize, c=None)\n--\n\n"
             "d = x - k; s += d; q += d * d (and c += (d * d) * d when c is given) over n\n"
             "values (x float32 when itemsize is 4, float64 when 8; k, s, q, c float64).";

PyObject *moments_shifted_add(PyObject *self, PyObject *args)
{
    Py_buffer xb, kb, sb, qb, cb = {0};
    PyObject *c_o = Py_None;
    int itemsize, third = 0;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*w*w*i|O", &xb, &kb, &sb, &qb, &itemsize, &c_o))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t n = kb.len / (Py_ssize_t)sizeof(double);
    if (c_o != Py_None) {
        if (PyObject_GetBuffer(c_o, &cb, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0)
            goto done;
        third = 1;
    }
    if ((itemsize != 4 && itemsize != 8) || sb.len != kb.len || qb.len != kb.len || xb.len != n * itemsize || (third && cb.len != kb.len)) {
        PyErr_SetString(PyExc_ValueError, "shifted_add: buffer sizes do not match");
        goto done;
    }
    {
        const double *k = (const double *)kb.buf;
        double *s = (double *)sb.buf, *q = (double *)qb.buf, *c = third ? (double *)cb.buf : NULL;
        Py_BEGIN_ALLOW_THREADS
        if (third && itemsize == 4)
            SHIFT3_LOOP(float);
        else if (third)
            SHIFT3_LOOP(double);
        else if (itemsize == 4)
            SHIFT_LOOP(float);
        else
            SHIFT_LOOP(double);
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    if (third)
        PyBuffer_Release(&cb);
    PyBuffer_Release(&xb);
    PyBuffer_Release(&kb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&qb);
    return result;
}

const char moments_merge_doc[] =
             "merge_moments(ma, m2a, mb, m2b, c1, c2, m3a=None, m3b=None, na=0, nb=0)\n--\n\n"
             "Chan et al.'s merge in place, per value: delta = mb - ma; m2a += m2b;\n"
             "m2a += (delta * delta) * c1; ma += delta * c2 (c1 = na nb / n, c2 = nb / n).\n"
             "With m3a and m3b (Pebay 2008), first, with the old m2a:\n"
             "m3a = ((m3a + m3b) + ((delta * delta) * delta) * c3) + ((3 delta) (na m2b - nb m2a)) / n,\n"
             "c3 = (na nb (na - nb)) / (n n), n = na + nb.";

PyObject *moments_merge(PyObject *self, PyObject *args)
{
    Py_buffer mab, m2ab, mbb, m2bb, m3ab = {0}, m3bb = {0};
    PyObject *m3a_o = Py_None, *m3b_o = Py_None;
    double c1, c2, na = 0.0, nb = 0.0;
    int third = 0;
    (void)self;
    if (!PyArg_ParseTuple(args, "w*w*y*y*dd|OOdd", &mab, &m2ab, &mbb, &m2bb, &c1, &c2, &m3a_o, &m3b_o, &na, &nb))
        return NULL;
    PyObject *result = NULL;
    if ((m3a_o == Py_None) != (m3b_o == Py_None)) {
        PyErr_SetString(PyExc_ValueError, "merge_moments: give both third moments or neither");
        goto done;
    }
    if (m3a_o != Py_None) {
        if (PyObject_GetBuffer(m3a_o, &m3ab, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0)
            goto done;
        third = 1;
        if (PyObject_GetBuffer(m3b_o, &m3bb, PyBUF_C_CONTIGUOUS) < 0)
            goto done;
        third = 2;
    }
    if (m2ab.len != mab.len || mbb.len != mab.len || m2bb.len != mab.len || (third && (m3ab.len != mab.len || m3bb.len != mab.len))
        || (third && !(na > 0.0 && nb > 0.0))) {
        PyErr_SetString(PyExc_ValueError, "merge_moments: buffer sizes do not match (or na, nb not positive)");
        goto done;
    }
    {
        Py_ssize_t n = mab.len / (Py_ssize_t)sizeof(double);
        double *ma = (double *)mab.buf, *m2a = (double *)m2ab.buf;
        const double *mb = (const double *)mbb.buf, *m2b = (const double *)m2bb.buf;
        double *m3a = third ? (double *)m3ab.buf : NULL;
        const double *m3b = third ? (const double *)m3bb.buf : NULL;
        const double nn = na + nb, c3 = (na * nb * (na - nb)) / (nn * nn);
        Py_BEGIN_ALLOW_THREADS
        if (third) {
            for (Py_ssize_t i = 0; i < n; i++) {
                double delta = mb[i] - ma[i];
                double m3 = m3a[i] + m3b[i];
                double d3 = delta * delta;
                d3 *= delta;
                d3 *= c3;
                m3 += d3;
                double u = na * m2b[i] - nb * m2a[i];
                double e = 3.0 * delta;
                e *= u;
                e /= nn;
                m3a[i] = m3 + e;
                chan_merge2(delta, &ma[i], &m2a[i], m2b[i], c1, c2);
            }
        } else {
            for (Py_ssize_t i = 0; i < n; i++)
                chan_merge2(mb[i] - ma[i], &ma[i], &m2a[i], m2b[i], c1, c2);
        }
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    if (third >= 1)
        PyBuffer_Release(&m3ab);
    if (third >= 2)
        PyBuffer_Release(&m3bb);
    PyBuffer_Release(&mab);
    PyBuffer_Release(&m2ab);
    PyBuffer_Release(&mbb);
    PyBuffer_Release(&m2bb);
    return result;
}

const char moments_finish_doc[] =
             "shifted_moments(k, s, q, n, mean, m2, c=None, m3=None)\n--\n\n"
             "mean = k + s / n; m2 = max(q - (s * s) / n, 0) per value (float64 buffers); with c\n"
             "and m3: m3 = c - (s / n) (3 q - 2 (s * s) / n), the third central moment of the\n"
             "shifted data (exactly 0 for constant data).";

PyObject *moments_finish(PyObject *self, PyObject *args)
{
    Py_buffer kb, sb, qb, mb, m2b, cb = {0}, m3b = {0};
    PyObject *c_o = Py_None, *m3_o = Py_None;
    double n;
    int third = 0;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*dw*w*|OO", &kb, &sb, &qb, &n, &mb, &m2b, &c_o, &m3_o))
        return NULL;
    PyObject *result = NULL;
    if ((c_o == Py_None) != (m3_o == Py_None)) {
        PyErr_SetString(PyExc_ValueError, "shifted_moments: give both c and m3 or neither");
        goto done;
    }
    if (c_o != Py_None) {
        if (PyObject_GetBuffer(c_o, &cb, PyBUF_C_CONTIGUOUS) < 0)
            goto done;
        third = 1;
        if (PyObject_GetBuffer(m3_o, &m3b, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0)
            goto done;
        third = 2;
    }
    if (sb.len != kb.len || qb.len != kb.len || mb.len != kb.len || m2b.len != kb.len || (third && (cb.len != kb.len || m3b.len != kb.len))) {
        PyErr_SetString(PyExc_ValueError, "shifted_moments: buffer sizes do not match");
        goto done;
    }
    {
        Py_ssize_t m = kb.len / (Py_ssize_t)sizeof(double);
        const double *k = (const double *)kb.buf, *sv = (const double *)sb.buf, *q = (const double *)qb.buf;
        const double *c = third ? (const double *)cb.buf : NULL;
        double *mean = (double *)mb.buf, *m2 = (double *)m2b.buf, *m3 = third ? (double *)m3b.buf : NULL;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < m; i++) {
            double si = sv[i];
            mean[i] = k[i] + si / n;
            double t = si * si;
            t /= n;
            double v = q[i] - t;
            m2[i] = v < 0.0 ? 0.0 : v;
            if (m3) {
                double u = 3.0 * q[i] - 2.0 * t;
                m3[i] = c[i] - (si / n) * u;
            }
        }
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    if (third >= 1)
        PyBuffer_Release(&cb);
    if (third >= 2)
        PyBuffer_Release(&m3b);
    PyBuffer_Release(&kb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&qb);
    PyBuffer_Release(&mb);
    PyBuffer_Release(&m2b);
    return result;
}
