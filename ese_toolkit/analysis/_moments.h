/* The one moments algorithm of ese_toolkit (analysis and bias gate), shared by the
 * translation units of the _kernels extension (_kernels.c, _moments.c).
 *
 * Within a chunk: sums of the samples shifted by a sample k (Chan, Golub and
 * LeVeque 1983), with the third power for the gates' skewness; between
 * chunks: Chan et al.'s pairwise merge of mean and M2 (and Pebay's of M3,
 * in _moments.c). Built with -ffp-contract=off: no fused multiply-adds, so
 * the numpy fallbacks in kernel.py give the same bits.
 */
#ifndef ESE_MOMENTS_H
#define ESE_MOMENTS_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

/* The one per-sample step of the moments algorithm: sums of the data shifted
 * by a sample k (Chan, Golub and LeVeque 1983). shift_first starts them at a
 * sample (k = x, sums 0), so constant data give exactly zero moments. */
static inline void shift_first(double x, double *k, double *s, double *q)
{
    *k = x;
    *s = 0.0;
    *q = 0.0;
}

static inline void shift_add2(double x, double k, double *s, double *q)
{
    double d = x - k;
    *s += d;
    *q += d * d;
}

static inline void shift_add3(double x, double k, double *s, double *q, double *c)
{
    double d = x - k;
    *s += d;
    double d2 = d * d;
    *q += d2;
    *c += d2 * d;
}

/* One sample into the sums: the first starts them (shift_first), later ones add. */
static inline void shift_step2(double x, int first, double *k, double *s, double *q)
{
    if (first)
        shift_first(x, k, s, q);
    else
        shift_add2(x, *k, s, q);
}

/* Chan et al.'s merge of mean and M2 for one value, delta = mb - ma. */
static inline void chan_merge2(double delta, double *ma, double *m2a, double m2b, double c1, double c2)
{
    double m2 = *m2a + m2b;
    double d2 = delta * delta;
    d2 *= c1;
    *m2a = m2 + d2;
    *ma += delta * c2;
}

/* An optional C-contiguous buffer argument (writable when asked): None leaves
 * b empty (b->obj and b->buf NULL; PyBuffer_Release ignores it, so a caller releases
 * every buffer unconditionally). Returns 1 when a buffer was taken, 0 for
 * None, -1 with the Python error set. */
static inline int optional_buffer(PyObject *o, Py_buffer *b, int writable)
{
    b->obj = NULL;
    b->buf = NULL;
    if (o == Py_None)
        return 0;
    if (PyObject_GetBuffer(o, b, PyBUF_C_CONTIGUOUS | (writable ? PyBUF_WRITABLE : 0)) < 0) {
        b->obj = NULL;
        return -1;
    }
    return 1;
}

/* The Python entry points of _moments.c (listed in _kernels.c's method table). */
PyObject *moments_shifted_add(PyObject *self, PyObject *args);
PyObject *moments_merge(PyObject *self, PyObject *args);
PyObject *moments_finish(PyObject *self, PyObject *args);
PyObject *moments_gates_level(PyObject *self, PyObject *args);
extern const char moments_shifted_add_doc[];
extern const char moments_merge_doc[];
extern const char moments_finish_doc[];
extern const char moments_gates_level_doc[];

#endif
