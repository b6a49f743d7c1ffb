/* Fused kernels of the bias gate's read loop (ese_toolkit.gates.accumulate).
 *
 * numpy needs one pass over memory per operation of the Welford update with
 * the third central moment (Pebay 2008); this does the same floating-point
 * operations, in the same order, in one pass, so its results are
 * bit-identical to ese_toolkit.stats.Moments.add (built with
 * -ffp-contract=off: no fused multiply-adds). Kernel only: no Python objects
 * beyond the buffers, the GIL released while it runs. (The luminance of
 * planes is ese_toolkit.analysis.kernel.luminance's C pass.)
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

PyDoc_STRVAR(welford_doc,
             "welford(x, mean, m2, m3, n)\n--\n\n"
             "One Welford update of float64 mean, m2 (and m3 unless it is None) with the\n"
             "float64 sample x; n is the count after the update (n >= 2). Per element:\n"
             "d = x - mean; dn = d / n; m3 += (d dn (n-1)) dn (n-2) - 3 dn m2;\n"
             "mean += dn; m2 += d (x - mean).");

static PyObject *py_welford(PyObject *self, PyObject *args)
{
    Py_buffer xb, mb, m2b, m3b;
    PyObject *m3o;
    Py_ssize_t count;
    int third;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*w*w*On", &xb, &mb, &m2b, &m3o, &count))
        return NULL;
    third = m3o != Py_None;
    if (third && PyObject_GetBuffer(m3o, &m3b, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0) {
        PyBuffer_Release(&xb);
        PyBuffer_Release(&mb);
        PyBuffer_Release(&m2b);
        return NULL;
    }
    PyObject *result = NULL;
    Py_ssize_t n = mb.len / (Py_ssize_t)sizeof(double);
    if (count < 2 || xb.len != mb.len || m2b.len != mb.len || (third && m3b.len != mb.len)) {
        PyErr_SetString(PyExc_ValueError, "welford: buffer sizes do not match (or n < 2)");
        goto done;
    }
    {
        const double *x = (const double *)xb.buf;
        double *mean = (double *)mb.buf, *m2 = (double *)m2b.buf;
        double *m3 = third ? (double *)m3b.buf : NULL;
        const double nn = (double)count, n1 = (double)(count - 1), n2 = (double)(count - 2);
        Py_BEGIN_ALLOW_THREADS
        if (third) {
            for (Py_ssize_t i = 0; i < n; i++) {
                double xi = x[i];
                double d = xi - mean[i];
                double dn = d / nn;
                double term = d * dn * n1;
                m3[i] += term * dn * n2 - 3.0 * dn * m2[i];
                mean[i] += dn;
                m2[i] += d * (xi - mean[i]);
            }
        } else {
            for (Py_ssize_t i = 0; i < n; i++) {
                double xi = x[i];
                double d = xi - mean[i];
                mean[i] += d / nn;
                m2[i] += d * (xi - mean[i]);
            }
        }
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&xb);
    PyBuffer_Release(&mb);
    PyBuffer_Release(&m2b);
    if (third)
        PyBuffer_Release(&m3b);
    return result;
}

static PyMethodDef gate_methods[] = {
    {"welford", py_welford, METH_VARARGS, welford_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef gate_module = {
    PyModuleDef_HEAD_INIT, "_gates", "Fused kernel of ese_toolkit.gates (see accumulate.py).",
    -1, gate_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__gates(void) { return PyModule_Create(&gate_module); }
