/* Fused per-render kernels of the analysis (ese_toolkit.analysis.kernel).
 *
 * numpy needs one pass over memory per operation; these do the same
 * floating-point operations, in the same order, in one pass, so their results
 * are bit-identical to the numpy fallbacks in kernel.py. Kernels only: no
 * Python objects beyond the buffers, the GIL released while they run.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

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

/* d = x[i] - k[i]; s[i] += d; q[i] += d * d */
#define SHIFT_LOOP(T)                                                          \
    do {                                                                       \
        const T *x = (const T *)xb.buf;                                        \
        for (Py_ssize_t i = 0; i < n; i++) {                                   \
            double d = (double)x[i] - k[i];                                    \
            s[i] += d;                                                         \
            q[i] += d * d;                                                     \
        }                                                                      \
    } while (0)

PyDoc_STRVAR(shifted_add_doc,
             "shifted_add(x, k, s, q, itemsize)\n--\n\n"
             "d = x - k; s += d; q += d * d over n values (x float32 when itemsize is 4,\n"
             "float64 when 8; k, s, q float64).");

static PyObject *py_shifted_add(PyObject *self, PyObject *args)
{
    Py_buffer xb, kb, sb, qb;
    int itemsize;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*w*w*i", &xb, &kb, &sb, &qb, &itemsize))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t n = kb.len / (Py_ssize_t)sizeof(double);
    if ((itemsize != 4 && itemsize != 8) || sb.len != kb.len || qb.len != kb.len || xb.len != n * itemsize) {
        PyErr_SetString(PyExc_ValueError, "shifted_add: buffer sizes do not match");
        goto done;
    }
    {
        const double *k = (const double *)kb.buf;
        double *s = (double *)sb.buf, *q = (double *)qb.buf;
        Py_BEGIN_ALLOW_THREADS
        if (itemsize == 4)
            SHIFT_LOOP(float);
        else
            SHIFT_LOOP(double);
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&xb);
    PyBuffer_Release(&kb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&qb);
    return result;
}

static PyMethodDef kernel_methods[] = {
    {"luma_error", py_luma_error, METH_VARARGS, luma_error_doc},
    {"shifted_add", py_shifted_add, METH_VARARGS, shifted_add_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef kernel_module = {
    PyModuleDef_HEAD_INIT, "_kernels", "Fused per-render kernels of ese_toolkit.analysis (see kernel.py).",
    -1, kernel_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&kernel_module); }
