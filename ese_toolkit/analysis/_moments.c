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
    int itemsize, third;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*w*w*i|O", &xb, &kb, &sb, &qb, &itemsize, &c_o))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t n = kb.len / (Py_ssize_t)sizeof(double);
    if ((third = optional_buffer(c_o, &cb, 1)) < 0)
        goto done;
    if ((itemsize != 4 && itemsize != 8) || sb.len != kb.len || qb.len != kb.len || xb.len != n * itemsize || (third && cb.len != kb.len)) {
        PyErr_SetString(PyExc_ValueError, "shifted_add: buffer sizes do not match");
        goto done;
    }
    {
        const double *k = (const double *)kb.buf;
        double *s = (double *)sb.buf, *q = (double *)qb.buf, *c = (double *)cb.buf;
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
    if ((third = optional_buffer(m3a_o, &m3ab, 1)) < 0 || optional_buffer(m3b_o, &m3bb, 0) < 0)
        goto done;
    if (m2ab.len != mab.len || mbb.len != mab.len || m2bb.len != mab.len || (third && (m3ab.len != mab.len || m3bb.len != mab.len))
        || (third && !(na > 0.0 && nb > 0.0))) {
        PyErr_SetString(PyExc_ValueError, "merge_moments: buffer sizes do not match (or na, nb not positive)");
        goto done;
    }
    {
        Py_ssize_t n = mab.len / (Py_ssize_t)sizeof(double);
        double *ma = (double *)mab.buf, *m2a = (double *)m2ab.buf;
        const double *mb = (const double *)mbb.buf, *m2b = (const double *)m2bb.buf;
        double *m3a = (double *)m3ab.buf;  /* NULL without the third moment */
        const double *m3b = (const double *)m3bb.buf;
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
    PyBuffer_Release(&m3ab);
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
    if ((third = optional_buffer(c_o, &cb, 0)) < 0 || optional_buffer(m3_o, &m3b, 1) < 0)
        goto done;
    if (sb.len != kb.len || qb.len != kb.len || mb.len != kb.len || m2b.len != kb.len || (third && (cb.len != kb.len || m3b.len != kb.len))) {
        PyErr_SetString(PyExc_ValueError, "shifted_moments: buffer sizes do not match");
        goto done;
    }
    {
        Py_ssize_t m = kb.len / (Py_ssize_t)sizeof(double);
        const double *k = (const double *)kb.buf, *sv = (const double *)sb.buf, *q = (const double *)qb.buf;
        const double *c = (const double *)cb.buf;  /* c, m3: NULL when not given */
        double *mean = (double *)mb.buf, *m2 = (double *)m2b.buf, *m3 = (double *)m3b.buf;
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
    PyBuffer_Release(&cb);
    PyBuffer_Release(&m3b);
    PyBuffer_Release(&kb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&qb);
    PyBuffer_Release(&mb);
    PyBuffer_Release(&m2b);
    return result;
}

/* The bias gate's pixel level in one pass over a render's scalar image y
 * (h x w x c, float64): the shifted-sum update with the third power (first:
 * k = y, sums 0), the extremes, and the 2 x 2 block sums of the next level
 * in numpy's order, (y[2i,2j] + y[2i+1,2j]) + (y[2i,2j+1] + y[2i+1,2j+1])
 * (a last odd row or column is its own block), with their means
 * (sum / count). */
const char moments_gates_level_doc[] =
             "gates_level(y, h, w, c, k, s, q, cube, first, sums2, counts2, mean2)\n--\n\n"
             "The gates' pixel level of one render in one pass: the shifted sums of y (float64\n"
             "h x w x c) into k, s, q, cube (first: k = y, sums 0); the 2 x 2 block sums of y\n"
             "into sums2 and sums2 / counts2 into mean2 (ceil(h/2) x ceil(w/2) (x c)). Returns\n"
             "(min, max) of y.";

static inline void block_cell(const double *y, Py_ssize_t w, Py_ssize_t c, Py_ssize_t i, Py_ssize_t j, Py_ssize_t ch, Py_ssize_t h,
                              double *out)
{
    /* rows first, then columns, as kernel.block_sums2 adds them */
    Py_ssize_t r0 = 2 * i, c0 = 2 * j;
    int two_r = r0 + 1 < h, two_c = c0 + 1 < w;
    double a = y[(r0 * w + c0) * c + ch];
    if (two_r)
        a = a + y[((r0 + 1) * w + c0) * c + ch];
    if (two_c) {
        double b = y[(r0 * w + c0 + 1) * c + ch];
        if (two_r)
            b = b + y[((r0 + 1) * w + c0 + 1) * c + ch];
        a = a + b;
    }
    *out = a;
}

PyObject *moments_gates_level(PyObject *self, PyObject *args)
{
    Py_buffer yb, kb, sb, qb, cb, s2b, n2b, m2b;
    Py_ssize_t h, w, c;
    int first;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*nnnw*w*w*w*pw*y*w*", &yb, &h, &w, &c, &kb, &sb, &qb, &cb, &first, &s2b, &n2b, &m2b))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t n = h * w * c, h2 = (h + 1) / 2, w2 = (w + 1) / 2, nd = (Py_ssize_t)sizeof(double);
    if (h < 1 || w < 1 || c < 1 || yb.len != n * nd || kb.len != yb.len || sb.len != yb.len || qb.len != yb.len || cb.len != yb.len
        || s2b.len != h2 * w2 * c * nd || m2b.len != s2b.len || n2b.len != h2 * w2 * nd) {
        PyErr_SetString(PyExc_ValueError, "gates_level: buffer sizes do not match");
        goto done;
    }
    {
        const double *y = (const double *)yb.buf, *cnt = (const double *)n2b.buf;
        double *k = (double *)kb.buf, *s = (double *)sb.buf, *q = (double *)qb.buf, *cube = (double *)cb.buf;
        double *sums = (double *)s2b.buf, *mean = (double *)m2b.buf;
        double lo = y[0], hi = y[0];
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < h2; i++) {  /* by pairs of rows: the blocks read what the update just read */
            Py_ssize_t lo_i = 2 * i * w * c, hi_i = (2 * i + 2 < h ? 2 * i + 2 : h) * w * c;
            for (Py_ssize_t t = lo_i; t < hi_i; t++) {
                double x = y[t];
                if (x < lo) lo = x;
                if (x > hi) hi = x;
                if (first) {
                    shift_first(x, &k[t], &s[t], &q[t]);
                    cube[t] = 0.0;
                } else
                    shift_add3(x, k[t], &s[t], &q[t], &cube[t]);
            }
            if (c == 1 && 2 * i + 1 < h) {  /* the common case, without per-cell branches */
                const double *a = y + 2 * i * w, *b = a + w;
                double *so = sums + i * w2, *mo = mean + i * w2;
                const double *co = cnt + i * w2;
                for (Py_ssize_t j = 0; j < w / 2; j++) {
                    double v = (a[2 * j] + b[2 * j]) + (a[2 * j + 1] + b[2 * j + 1]);
                    so[j] = v;
                    mo[j] = v / co[j];
                }
                if (w % 2) {
                    so[w2 - 1] = a[w - 1] + b[w - 1];
                    mo[w2 - 1] = so[w2 - 1] / co[w2 - 1];
                }
                continue;
            }
            for (Py_ssize_t j = 0; j < w2; j++)
                for (Py_ssize_t ch = 0; ch < c; ch++) {
                    Py_ssize_t o = (i * w2 + j) * c + ch;
                    block_cell(y, w, c, i, j, ch, h, &sums[o]);
                    mean[o] = sums[o] / cnt[i * w2 + j];
                }
        }
        Py_END_ALLOW_THREADS
        result = Py_BuildValue("dd", lo, hi);
    }
done:
    PyBuffer_Release(&yb);
    PyBuffer_Release(&kb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&qb);
    PyBuffer_Release(&cb);
    PyBuffer_Release(&s2b);
    PyBuffer_Release(&n2b);
    PyBuffer_Release(&m2b);
    return result;
}
