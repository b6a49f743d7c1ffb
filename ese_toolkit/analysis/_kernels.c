/* Fused per-render kernels of the analysis and the bias gate (ese_toolkit.analysis.kernel).
 *
 * One moments algorithm for both: within a chunk, sums of the data shifted by
 * a sample (shifted_add, pixels_update, render_update; with the third-moment
 * sum for the gates), turned into mean, M2 (and M3) by shifted_moments; chunks
 * merged by Chan et al.'s (and Pebay's) pairwise formulas (merge_moments).
 *
 * numpy needs one pass over memory per operation; these do the same
 * floating-point operations, in the same order, in one pass, so their results
 * are bit-identical to the numpy fallbacks in kernel.py. Kernels only: no
 * Python objects beyond the buffers, the GIL released while they run.
 */
#include "_moments.h" /* Python.h, and the moments algorithm's step functions */
#include <stdint.h>

/* out[i] = ((x[i*c] * w0 + x[i*c+1] * w1) + x[i*c+2] * w2) - ref[i] */
#define LUMA_LOOP(T)                                                           \
    do {                                                                       \
        const T *x = (const T *)px;                                            \
        for (Py_ssize_t i = 0; i < n; i++) {                                   \
            const T *p = x + i * c;                                            \
            double y = (double)p[0] * w0;                                      \
            y += (double)p[1] * w1;                                            \
            y += (double)p[2] * w2;                                            \
            out[i] = y - ref[i];                                               \
        }                                                                      \
    } while (0)

PyDoc_STRVAR(luma_error_doc,
             "luma_error(out, px, ref, itemsize, channels, w0, w1, w2)\n--\n\n"
             "out[i] = ((R w0 + G w1) + B w2) - ref[i] for n pixels of px (float32 when\n"
             "itemsize is 4, float64 when 8; `channels` interleaved values per pixel, R, G, B\n"
             "first). out and ref: n float64 values.");

static PyObject *py_luma_error(PyObject *self, PyObject *args)
{
    Py_buffer ob, pb, rb;
    int itemsize, c;
    double w0, w1, w2;
    (void)self;
    if (!PyArg_ParseTuple(args, "w*y*y*iiddd", &ob, &pb, &rb, &itemsize, &c, &w0, &w1, &w2))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t n = ob.len / (Py_ssize_t)sizeof(double);
    if ((itemsize != 4 && itemsize != 8) || c < 3 || rb.len != ob.len || pb.len != n * c * itemsize) {
        PyErr_SetString(PyExc_ValueError, "luma_error: buffer sizes do not match");
        goto done;
    }
    {
        double *out = (double *)ob.buf;
        const double *ref = (const double *)rb.buf;
        const void *px = pb.buf;
        Py_BEGIN_ALLOW_THREADS
        if (itemsize == 4)
            LUMA_LOOP(float);
        else
            LUMA_LOOP(double);
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&ob);
    PyBuffer_Release(&pb);
    PyBuffer_Release(&rb);
    return result;
}

/* ------------------------------------------------------------------ planes
 * The per-render pass on separate channel planes (as OpenEXR decodes them):
 * every plane is n contiguous values, float32 (itemsize 4) or float64 (8). */

#define MAX_PLANES 64

typedef struct {
    Py_buffer b[MAX_PLANES];
    int n;
} Planes;

static void planes_release(Planes *p)
{
    for (int i = 0; i < p->n; i++)
        PyBuffer_Release(&p->b[i]);
    p->n = 0;
}

/* Fill `p` from a tuple of buffers of n values each; 0 on success. */
static int planes_get(PyObject *seq, int itemsize, Py_ssize_t n, Planes *p)
{
    p->n = 0;
    if (!PyTuple_Check(seq) || PyTuple_GET_SIZE(seq) < 1 || PyTuple_GET_SIZE(seq) > MAX_PLANES) {
        PyErr_SetString(PyExc_ValueError, "planes: a tuple of 1 to 64 buffers");
        return -1;
    }
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(seq); i++) {
        if (PyObject_GetBuffer(PyTuple_GET_ITEM(seq, i), &p->b[p->n], PyBUF_C_CONTIGUOUS) < 0) {
            planes_release(p);
            return -1;
        }
        p->n++;
        if (p->b[i].len != n * itemsize) {
            planes_release(p);
            PyErr_SetString(PyExc_ValueError, "planes: buffer sizes do not match");
            return -1;
        }
    }
    return 0;
}

#define PLANE(T, p, c, i) (((const T *)(p)->b[(c)].buf)[(i)])

PyDoc_STRVAR(all_finite_doc,
             "all_finite(planes, itemsize)\n--\n\n"
             "True when no value of any plane (a tuple of equally long float32 or float64\n"
             "buffers) is NaN or infinite.");

/* Non-finite values have every exponent bit set: OR the test over blocks
 * (vectorisable integer work), stop at the first block that has one. */
#define FINITE_LOOP(T, U, MASK)                                                \
    do {                                                                       \
        for (int c = 0; c < pl.n && ok; c++) {                                 \
            const U *x = (const U *)pl.b[c].buf;                               \
            Py_ssize_t m = pl.b[c].len / (Py_ssize_t)sizeof(T);                \
            for (Py_ssize_t i = 0; i < m && ok; i += 4096) {                   \
                int bad = 0;                                                   \
                Py_ssize_t e = i + 4096 < m ? i + 4096 : m;                    \
                for (Py_ssize_t j = i; j < e; j++)                             \
                    bad |= (x[j] & (MASK)) == (MASK);                          \
                if (bad) ok = 0;                                               \
            }                                                                  \
        }                                                                      \
    } while (0)

static PyObject *py_all_finite(PyObject *self, PyObject *args)
{
    PyObject *seq;
    int itemsize;
    (void)self;
    if (!PyArg_ParseTuple(args, "Oi", &seq, &itemsize))
        return NULL;
    if (itemsize != 4 && itemsize != 8) {
        PyErr_SetString(PyExc_ValueError, "all_finite: itemsize must be 4 or 8");
        return NULL;
    }
    if (!PyTuple_Check(seq) || PyTuple_GET_SIZE(seq) < 1) {
        PyErr_SetString(PyExc_ValueError, "all_finite: a tuple of buffers");
        return NULL;
    }
    Py_buffer b0;
    if (PyObject_GetBuffer(PyTuple_GET_ITEM(seq, 0), &b0, PyBUF_C_CONTIGUOUS) < 0)
        return NULL;
    Py_ssize_t n = b0.len / itemsize;
    PyBuffer_Release(&b0);
    Planes pl;
    if (planes_get(seq, itemsize, n, &pl) < 0)
        return NULL;
    int ok = 1;
    Py_BEGIN_ALLOW_THREADS
    if (itemsize == 4)
        FINITE_LOOP(float, uint32_t, 0x7f800000u);
    else
        FINITE_LOOP(double, uint64_t, 0x7ff0000000000000ull);
    Py_END_ALLOW_THREADS
    planes_release(&pl);
    return PyBool_FromLong(ok);
}

/* The shifted-data update of interleaved accumulators (n pixels x C channels)
 * from planar values: d = x - k; s += d; q += d * d (first: k = x, s = q = 0);
 * PIXEL_STEP: pixel i's C channels (also in RENDER_LOOP). */
#define PIXEL_STEP(T, i, first)                                                \
    for (int c = 0; c < C; c++) {                                              \
        Py_ssize_t j = (i) * C + c;                                            \
        shift_step2((double)PLANE(T, &pl, c, (i)), (first), &pk[j], &ps[j], &pq[j]); \
    }

#define PIXELS_LOOP(T)                                                         \
    do {                                                                       \
        for (Py_ssize_t i = 0; i < n; i++)                                     \
            PIXEL_STEP(T, i, first)                                            \
    } while (0)

PyDoc_STRVAR(pixels_update_doc,
             "pixels_update(planes, itemsize, k, s, q, first)\n--\n\n"
             "Shifted-data moments of the planes' values into interleaved float64\n"
             "k, s, q (n x C): d = x - k; s += d; q += d * d; first: k = x, s = q = 0.");

static PyObject *py_pixels_update(PyObject *self, PyObject *args)
{
    PyObject *seq;
    int itemsize, first;
    Py_buffer kb, sb, qb;
    (void)self;
    if (!PyArg_ParseTuple(args, "Oiw*w*w*p", &seq, &itemsize, &kb, &sb, &qb, &first))
        return NULL;
    PyObject *result = NULL;
    Planes pl = {.n = 0};
    int C = PyTuple_Check(seq) ? (int)PyTuple_GET_SIZE(seq) : 0;
    Py_ssize_t n = C ? kb.len / (Py_ssize_t)sizeof(double) / C : 0;
    if ((itemsize != 4 && itemsize != 8) || C < 1 || sb.len != kb.len || qb.len != kb.len || n * C * (Py_ssize_t)sizeof(double) != kb.len) {
        PyErr_SetString(PyExc_ValueError, "pixels_update: buffer sizes do not match");
        goto done;
    }
    if (planes_get(seq, itemsize, n, &pl) < 0)
        goto done;
    {
        double *pk = (double *)kb.buf, *ps = (double *)sb.buf, *pq = (double *)qb.buf;
        Py_BEGIN_ALLOW_THREADS
        if (itemsize == 4)
            PIXELS_LOOP(float);
        else
            PIXELS_LOOP(double);
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    planes_release(&pl);
    PyBuffer_Release(&kb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&qb);
    return result;
}

/* One render, luminance mode, in one pass over memory:
 *   e = ((x0 w0 + x1 w1) + x2 w2) - ref        (written to out)
 *   sum e^2, sum (prev - e)^2                  (row sums, then summed)
 *   error moments  (ek, es, eq) of e           (shifted data; first: k = e)
 *   pixel moments  (pk, ps, pq) of the planes  (when pk is given) */
#define RENDER_LOOP(T)                                                         \
    do {                                                                       \
        for (Py_ssize_t r = 0; r < n / width; r++) {                           \
            double row_e2 = 0.0, row_d2 = 0.0;                                 \
            for (Py_ssize_t i = r * width; i < (r + 1) * width; i++) {         \
                double y;                                                      \
                if (C == 1) y = (double)PLANE(T, &pl, 0, i);                   \
                else {                                                         \
                    y = (double)PLANE(T, &pl, 0, i) * w0;                      \
                    y += (double)PLANE(T, &pl, 1, i) * w1;                     \
                    y += (double)PLANE(T, &pl, 2, i) * w2;                     \
                }                                                              \
                double e = y - ref[i];                                         \
                out[i] = e;                                                    \
                row_e2 += e * e;                                               \
                if (prev) { double d = prev[i] - e; row_d2 += d * d; }         \
                shift_step2(e, efirst, &ek[i], &es[i], &eq[i]);                \
                if (pk)                                                        \
                    PIXEL_STEP(T, i, pfirst)                                   \
            }                                                                  \
            sum_e2 += row_e2;                                                  \
            sum_d2 += row_d2;                                                  \
        }                                                                      \
    } while (0)

PyDoc_STRVAR(render_update_doc,
             "render_update(planes, itemsize, width, ref, w0, w1, w2, out, prev, ek, es, eq, efirst,\n"
             "              pk, ps, pq, pfirst)\n--\n\n"
             "One render in luminance mode, one pass: out = Y - ref (Y = (x0 w0 + x1 w1) + x2 w2 of\n"
             "the first three planes, or the only plane); shifted-data moments of out into ek, es, eq; of every plane\n"
             "into interleaved pk, ps, pq when pk is not None. prev: the previous render's out, or\n"
             "None. Returns (sum of out^2, sum of (prev - out)^2), each summed by rows of `width`.");

static PyObject *py_render_update(PyObject *self, PyObject *args)
{
    PyObject *seq, *prev_o, *pk_o, *ps_o, *pq_o;
    int itemsize, efirst, pfirst;
    Py_ssize_t width;
    double w0, w1, w2;
    Py_buffer rb, ob, ekb, esb, eqb, prevb = {0}, pkb = {0}, psb = {0}, pqb = {0};
    (void)self;
    if (!PyArg_ParseTuple(args, "Oiny*dddw*Ow*w*w*pOOOp", &seq, &itemsize, &width, &rb, &w0, &w1, &w2, &ob, &prev_o,
                          &ekb, &esb, &eqb, &efirst, &pk_o, &ps_o, &pq_o, &pfirst))
        return NULL;
    PyObject *result = NULL;
    Planes pl = {.n = 0};
    Py_ssize_t n = ob.len / (Py_ssize_t)sizeof(double);
    int C = PyTuple_Check(seq) ? (int)PyTuple_GET_SIZE(seq) : 0;
    if ((itemsize != 4 && itemsize != 8) || C < 1 || C == 2 || width < 1 || n % width || rb.len != ob.len || ekb.len != ob.len
        || esb.len != ob.len || eqb.len != ob.len) {
        PyErr_SetString(PyExc_ValueError, "render_update: buffer sizes do not match");
        goto done;
    }
    switch (optional_buffer(prev_o, &prevb, 0)) {
    case -1:
        goto done;
    case 1:
        if (prevb.len != ob.len) {
            PyErr_SetString(PyExc_ValueError, "render_update: prev has the wrong size");
            goto done;
        }
    }
    if (pk_o != Py_None) {  /* pk given: ps and pq must be buffers too */
        if (PyObject_GetBuffer(pk_o, &pkb, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0
            || PyObject_GetBuffer(ps_o, &psb, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0
            || PyObject_GetBuffer(pq_o, &pqb, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0)
            goto done;
        Py_ssize_t want = n * C * (Py_ssize_t)sizeof(double);
        if (pkb.len != want || psb.len != want || pqb.len != want) {
            PyErr_SetString(PyExc_ValueError, "render_update: pixel accumulators have the wrong size");
            goto done;
        }
    }
    if (planes_get(seq, itemsize, n, &pl) < 0)
        goto done;
    {
        /* prev and pk, ps, pq: NULL when not given (their buffers left empty) */
        const double *ref = (const double *)rb.buf, *prev = (const double *)prevb.buf;
        double *out = (double *)ob.buf, *ek = (double *)ekb.buf, *es = (double *)esb.buf, *eq = (double *)eqb.buf;
        double *pk = (double *)pkb.buf, *ps = (double *)psb.buf, *pq = (double *)pqb.buf;
        double sum_e2 = 0.0, sum_d2 = 0.0;
        Py_BEGIN_ALLOW_THREADS
        if (itemsize == 4)
            RENDER_LOOP(float);
        else
            RENDER_LOOP(double);
        Py_END_ALLOW_THREADS
        result = Py_BuildValue("dd", sum_e2, sum_d2);
    }
done:
    planes_release(&pl);  /* the optional buffers are empty (obj NULL) when not taken */
    PyBuffer_Release(&prevb);
    PyBuffer_Release(&pkb);
    PyBuffer_Release(&psb);
    PyBuffer_Release(&pqb);
    PyBuffer_Release(&rb);
    PyBuffer_Release(&ob);
    PyBuffer_Release(&ekb);
    PyBuffer_Release(&esb);
    PyBuffer_Release(&eqb);
    return result;
}

PyDoc_STRVAR(luma_planes_doc,
             "luma_planes(planes, itemsize, out, w0, w1, w2)\n--\n\n"
             "out = (x0 w0 + x1 w1) + x2 w2 of the first three planes (float64 out).");

#define LUMA_PLANES_LOOP(T)                                                    \
    do {                                                                       \
        for (Py_ssize_t i = 0; i < n; i++) {                                   \
            double y = (double)PLANE(T, &pl, 0, i) * w0;                       \
            y += (double)PLANE(T, &pl, 1, i) * w1;                             \
            y += (double)PLANE(T, &pl, 2, i) * w2;                             \
            out[i] = y;                                                        \
        }                                                                      \
    } while (0)

static PyObject *py_luma_planes(PyObject *self, PyObject *args)
{
    PyObject *seq;
    int itemsize;
    Py_buffer ob;
    double w0, w1, w2;
    (void)self;
    if (!PyArg_ParseTuple(args, "Oiw*ddd", &seq, &itemsize, &ob, &w0, &w1, &w2))
        return NULL;
    PyObject *result = NULL;
    Planes pl = {.n = 0};
    Py_ssize_t n = ob.len / (Py_ssize_t)sizeof(double);
    if ((itemsize != 4 && itemsize != 8) || !PyTuple_Check(seq) || PyTuple_GET_SIZE(seq) < 3) {
        PyErr_SetString(PyExc_ValueError, "luma_planes: three or more planes of float32 or float64");
        goto done;
    }
    if (planes_get(seq, itemsize, n, &pl) < 0)
        goto done;
    {
        double *out = (double *)ob.buf;
        Py_BEGIN_ALLOW_THREADS
        if (itemsize == 4)
            LUMA_PLANES_LOOP(float);
        else
            LUMA_PLANES_LOOP(double);
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    planes_release(&pl);
    PyBuffer_Release(&ob);
    return result;
}

PyDoc_STRVAR(power_update_doc,
             "power_update(f, hw, acc, first, labels, wts, radial)\n--\n\n"
             "p = (re^2 + im^2) / hw of the complex128 values f (m values); acc = p (first)\n"
             "or acc += p; radial[labels[i]] += p[i] * wts[i] in order (numpy's bincount).");

static PyObject *py_power_update(PyObject *self, PyObject *args)
{
    Py_buffer fb, ab, lb, wb, rb;
    double hw;
    int first;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*dw*py*y*w*", &fb, &hw, &ab, &first, &lb, &wb, &rb))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t m = ab.len / (Py_ssize_t)sizeof(double);
    Py_ssize_t nb = rb.len / (Py_ssize_t)sizeof(double);
    if (fb.len != 2 * ab.len || lb.len != m * (Py_ssize_t)sizeof(long long) || wb.len != ab.len) {
        PyErr_SetString(PyExc_ValueError, "power_update: buffer sizes do not match");
        goto done;
    }
    {
        const double *f = (const double *)fb.buf, *w = (const double *)wb.buf;
        const long long *lab = (const long long *)lb.buf;
        double *acc = (double *)ab.buf, *rad = (double *)rb.buf;
        int bad = 0;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < m; i++) {
            double re = f[2 * i], im = f[2 * i + 1];
            double p = re * re + im * im;
            p /= hw;
            if (first) acc[i] = p; else acc[i] += p;
            long long k = lab[i];
            if (k < 0 || k >= nb) { bad = 1; break; }
            rad[k] += p * w[i];
        }
        Py_END_ALLOW_THREADS
        if (bad) {
            PyErr_SetString(PyExc_ValueError, "power_update: a label is out of range");
            goto done;
        }
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&fb);
    PyBuffer_Release(&ab);
    PyBuffer_Release(&lb);
    PyBuffer_Release(&wb);
    PyBuffer_Release(&rb);
    return result;
}

static PyMethodDef kernel_methods[] = {
    {"luma_error", py_luma_error, METH_VARARGS, luma_error_doc},
    {"shifted_add", moments_shifted_add, METH_VARARGS, moments_shifted_add_doc},
    {"all_finite", py_all_finite, METH_VARARGS, all_finite_doc},
    {"pixels_update", py_pixels_update, METH_VARARGS, pixels_update_doc},
    {"render_update", py_render_update, METH_VARARGS, render_update_doc},
    {"power_update", py_power_update, METH_VARARGS, power_update_doc},
    {"luma_planes", py_luma_planes, METH_VARARGS, luma_planes_doc},
    {"merge_moments", moments_merge, METH_VARARGS, moments_merge_doc},
    {"shifted_moments", moments_finish, METH_VARARGS, moments_finish_doc},
    {"gates_level", moments_gates_level, METH_VARARGS, moments_gates_level_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef kernel_module = {
    PyModuleDef_HEAD_INIT, "_kernels", "Fused per-render kernels of ese_toolkit.analysis (see kernel.py).",
    -1, kernel_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&kernel_module); }
