/* Kernels of the EXR scanline fast path (ese_toolkit.io.exr_scanline).
 *
 * OpenEXR's ZIP and ZIPS compressors store a chunk as zlib(interleave(delta(bytes))):
 * the bytes are split into their even and odd positions (two halves, the
 * even ones first), then each byte is stored as the difference to the one
 * before plus 128. `unzip_reorder` undoes both in one pass (after the inflate,
 * which libdeflate does), the exact inverse of OpenEXR's ImfZip.cpp. Kernels
 * only: no Python objects beyond the buffers, the GIL released while they run.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

PyDoc_STRVAR(unzip_reorder_doc,
             "unzip_reorder(dst, src)\n--\n\n"
             "Undo OpenEXR's ZIP predictor and byte interleave: `src` holds n inflated\n"
             "bytes, `dst` (writable, n bytes) receives the chunk's pixel bytes.");

#if defined(__SSE2__)
#include <emmintrin.h>

/* Inclusive prefix sum of 16 bytes (mod 256) plus the carried value in every lane. */
static inline __m128i prefix16(__m128i x, __m128i carry)
{
    x = _mm_add_epi8(x, _mm_slli_si128(x, 1));
    x = _mm_add_epi8(x, _mm_slli_si128(x, 2));
    x = _mm_add_epi8(x, _mm_slli_si128(x, 4));
    x = _mm_add_epi8(x, _mm_slli_si128(x, 8));
    return _mm_add_epi8(x, carry);
}

static inline __m128i last_byte(__m128i x) { /* the last byte of x in every lane */
    x = _mm_srli_si128(x, 15);
    x = _mm_unpacklo_epi8(x, x);
    x = _mm_unpacklo_epi16(x, x);
    return _mm_shuffle_epi32(x, 0);
}
#endif

/* t[i] = t[i-1] + s[i] - 128 (t[0] = s[0]) over the stored order; out[2k] = t[k],
 * out[2k+1] = t[half+k]. Both halves are summed side by side: the odd
 * half starts from the even half's total, found by one summing pass. */
static void unzip_reorder(uint8_t *out, const uint8_t *s, Py_ssize_t n)
{
    const Py_ssize_t half = (n + 1) / 2, odd = n - half;
    if (n == 0)
        return;
    /* t[half - 1] = sum of s[0 .. half-1] - 128 (half - 1), mod 256 */
    uint64_t sum = 0;
    Py_ssize_t i = 0;
#if defined(__SSE2__)
    __m128i acc = _mm_setzero_si128();
    for (; i + 16 <= half; i += 16)
        acc = _mm_add_epi64(acc, _mm_sad_epu8(_mm_loadu_si128((const __m128i *)(s + i)), _mm_setzero_si128()));
    sum = (uint64_t)_mm_cvtsi128_si64(acc) + (uint64_t)_mm_cvtsi128_si64(_mm_unpackhi_epi64(acc, acc));
#endif
    for (; i < half; i++)
        sum += s[i];
    const uint8_t total = (uint8_t)(sum - 128u * (uint64_t)(half - 1));
    uint8_t ta = 128, tb = total; /* t before the next byte of each half (t[-1] = 128 makes t[0] = s[0]) */
    const uint8_t *a = s, *b = s + half;
    Py_ssize_t k = 0;
#if defined(__SSE2__)
    const __m128i bias = _mm_set1_epi8((char)-128);
    __m128i ca = _mm_set1_epi8((char)ta), cb = _mm_set1_epi8((char)tb);
    for (; k + 16 <= odd; k += 16) {
        __m128i xa = prefix16(_mm_add_epi8(_mm_loadu_si128((const __m128i *)(a + k)), bias), ca);
        __m128i xb = prefix16(_mm_add_epi8(_mm_loadu_si128((const __m128i *)(b + k)), bias), cb);
        ca = last_byte(xa);
        cb = last_byte(xb);
        _mm_storeu_si128((__m128i *)(out + 2 * k), _mm_unpacklo_epi8(xa, xb));
        _mm_storeu_si128((__m128i *)(out + 2 * k + 16), _mm_unpackhi_epi8(xa, xb));
    }
    ta = (uint8_t)_mm_cvtsi128_si32(ca);
    tb = (uint8_t)_mm_cvtsi128_si32(cb);
#endif
    for (; k < odd; k++) {
        ta = (uint8_t)(ta + a[k] - 128);
        tb = (uint8_t)(tb + b[k] - 128);
        out[2 * k] = ta;
        out[2 * k + 1] = tb;
    }
    if (half > odd) /* n odd: the even half has one more byte */
        out[2 * k] = (uint8_t)(ta + a[k] - 128);
}

static PyObject *py_unzip_reorder(PyObject *self, PyObject *args)
{
    Py_buffer dst, src;
    if (!PyArg_ParseTuple(args, "w*y*", &dst, &src))
        return NULL;
    if (dst.len != src.len) {
        PyBuffer_Release(&dst);
        PyBuffer_Release(&src);
        PyErr_Format(PyExc_ValueError, "dst has %zd bytes, src %zd", dst.len, src.len);
        return NULL;
    }
    Py_BEGIN_ALLOW_THREADS
    unzip_reorder((uint8_t *)dst.buf, (const uint8_t *)src.buf, src.len);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&dst);
    PyBuffer_Release(&src);
    Py_RETURN_NONE;
}

PyDoc_STRVAR(scatter_lines_doc,
             "scatter_lines(src, scratch, planes, cols, row0, line, reorder)\n--\n\n"
             "Copy the channel runs of len(src) / line scanlines into their planes: line l, run\n"
             "(offset, nbytes) = cols[p] goes to bytes (row0 + l) * nbytes of planes[p]. reorder:\n"
             "src is an inflated ZIP chunk, undone into scratch first (unzip_reorder).");

#define MAX_RUNS 64

static PyObject *py_scatter_lines(PyObject *self, PyObject *args)
{
    Py_buffer src, scratch, pb[MAX_RUNS];
    PyObject *planes, *cols;
    Py_ssize_t row0, line, off[MAX_RUNS], len[MAX_RUNS];
    int reorder, np = 0, got = 0;
    PyObject *result = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*w*OOnnp", &src, &scratch, &planes, &cols, &row0, &line, &reorder))
        return NULL;
    if (!PyTuple_Check(planes) || !PyTuple_Check(cols) || PyTuple_GET_SIZE(planes) != PyTuple_GET_SIZE(cols)
        || PyTuple_GET_SIZE(planes) > MAX_RUNS || line < 1 || src.len % line || row0 < 0 || (reorder && scratch.len < src.len)) {
        PyErr_SetString(PyExc_ValueError, "scatter_lines: bad arguments");
        goto done;
    }
    np = (int)PyTuple_GET_SIZE(planes);
    const Py_ssize_t lines = src.len / line;
    for (int p = 0; p < np; p++) {
        if (!PyArg_ParseTuple(PyTuple_GET_ITEM(cols, p), "nn", &off[p], &len[p]))
            goto done;
        if (PyObject_GetBuffer(PyTuple_GET_ITEM(planes, p), &pb[p], PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0)
            goto done;
        got = p + 1;
        if (off[p] < 0 || len[p] < 0 || off[p] + len[p] > line || (row0 + lines) * len[p] > pb[p].len) {
            PyErr_SetString(PyExc_ValueError, "scatter_lines: a run does not fit its line or plane");
            goto done;
        }
    }
    Py_BEGIN_ALLOW_THREADS
    const uint8_t *base = (const uint8_t *)src.buf;
    if (reorder) {
        unzip_reorder((uint8_t *)scratch.buf, base, src.len);
        base = (const uint8_t *)scratch.buf;
    }
    for (Py_ssize_t l = 0; l < lines; l++)
        for (int p = 0; p < np; p++)
            memcpy((uint8_t *)pb[p].buf + (row0 + l) * len[p], base + l * line + off[p], (size_t)len[p]);
    Py_END_ALLOW_THREADS
    Py_INCREF(Py_None);
    result = Py_None;
done:
    for (int p = 0; p < got; p++)
        PyBuffer_Release(&pb[p]);
    PyBuffer_Release(&src);
    PyBuffer_Release(&scratch);
    return result;
}

static PyMethodDef exr_methods[] = {
    {"unzip_reorder", py_unzip_reorder, METH_VARARGS, unzip_reorder_doc},
    {"scatter_lines", py_scatter_lines, METH_VARARGS, scatter_lines_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef exr_module = {
    PyModuleDef_HEAD_INIT, "_exr", "Kernels of the EXR scanline fast path (see exr_scanline.py).",
    -1, exr_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__exr(void) { return PyModule_Create(&exr_module); }
