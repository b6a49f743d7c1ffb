/*
 * Kernels of the ese-toolkit toy integrator: ese_toolkit.render.toy._toy
 *
 * Every kernel fills a caller-provided, C-contiguous, writable float64 buffer
 * of H*W*3 values (row-major, RGB last) with one image of the toy scene.
 * The scene, its closed-form reference and the algorithms are documented in
 * ese_toolkit/render/toy/__init__.py; the scene constants arrive as a float64
 * parameter buffer whose layout is the enum below (and _PARAM_NAMES in
 * Python). There is no option parsing, I/O or file logic here.
 *
 * Random numbers are counter based (a splitmix64 hash of seed, stream and
 * counter), so an image depends on (algorithm, width, height, spp, seed,
 * params) only. The GIL is released while a kernel runs.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* Parameter layout (must match _PARAM_NAMES in __init__.py). */
enum {
    P_AMBIENT = 0,      /* 3: a_c, constant ambient light                 */
    P_GRADIENT = 3,     /* 3: g_c, sky gradient, multiplies (1 - y)       */
    P_LAMP = 6,         /* 3: h_c, soft lamp blob amplitude               */
    P_LAMP_X = 9,       /* lamp centre x                                  */
    P_LAMP_Y = 10,      /* lamp centre y                                  */
    P_LAMP_SIGMA = 11,  /* lamp Gaussian sigma                            */
    P_CAUSTIC = 12,     /* 3: k_c, caustic colour                         */
    P_WASH = 15,        /* beta, caustic floor everywhere                 */
    P_SPOT_X = 16,      /* caustic spot centre x                          */
    P_SPOT_Y = 17,      /* caustic spot centre y                          */
    P_SPOT_SX = 18,     /* caustic spot sigma in x                        */
    P_SPOT_SY = 19,     /* caustic spot sigma in y                        */
    P_LOBE_C = 20,      /* centre c of the caustic lobe in u1             */
    P_LOBE_S = 21,      /* width s of the (truncated Cauchy) lobe         */
    P_IS_S = 22,        /* width of the lobe `is` samples from            */
    P_CLAMP = 23,       /* per-sample, per-channel clamp of `pt-clamp`    */
    P_PLARGE = 24,      /* mcmc: probability of a large step              */
    P_S1 = 25,          /* mcmc: smallest small-step size                 */
    P_S2 = 26,          /* mcmc: largest small-step size, u dimensions    */
    P_S2_IMAGE = 27,    /* mcmc: largest small-step size, image x and y   */
    P_CHAIN_PIXELS = 28,/* mcmc: pixels per Markov chain                  */
    N_PARAMS = 29
};

enum { ALG_PT = 0, ALG_IS = 1, ALG_MCMC = 2, ALG_PT_CLAMP = 3, N_ALGORITHMS = 4 };

static const double LUM[3] = {0.212671, 0.715160, 0.072169};

typedef struct {
    double ambient[3], gradient[3], lamp[3], caustic[3];
    double lamp_x, lamp_y, lamp_k;          /* k = 1 / (2 sigma^2) */
    double wash, spot_x, spot_y, spot_kx, spot_ky;
    double lobe_c, lobe_s, lobe_norm;       /* L(u) = lobe_norm / ((u-c)^2 + s^2) */
    double is_s, is_norm, is_a0, is_span;   /* truncated Cauchy sampling      */
    double clamp;
    double p_large, s1, s2, s2_image, chain_pixels;
} Scene;

static void scene_init(Scene *sc, const double *p)
{
    for (int c = 0; c < 3; ++c) {
        sc->ambient[c] = p[P_AMBIENT + c];
        sc->gradient[c] = p[P_GRADIENT + c];
        sc->lamp[c] = p[P_LAMP + c];
        sc->caustic[c] = p[P_CAUSTIC + c];
    }
    sc->lamp_x = p[P_LAMP_X];
    sc->lamp_y = p[P_LAMP_Y];
    sc->lamp_k = 1.0 / (2.0 * p[P_LAMP_SIGMA] * p[P_LAMP_SIGMA]);
    sc->wash = p[P_WASH];
    sc->spot_x = p[P_SPOT_X];
    sc->spot_y = p[P_SPOT_Y];
    sc->spot_kx = 1.0 / (2.0 * p[P_SPOT_SX] * p[P_SPOT_SX]);
    sc->spot_ky = 1.0 / (2.0 * p[P_SPOT_SY] * p[P_SPOT_SY]);
    sc->lobe_c = p[P_LOBE_C];
    sc->lobe_s = p[P_LOBE_S];
    {
        double c = sc->lobe_c, s = sc->lobe_s;
        double z = atan((1.0 - c) / s) + atan(c / s); /* pi * mass on [0,1] */
        sc->lobe_norm = s / z;
    }
    sc->is_s = p[P_IS_S];
    {
        double c = sc->lobe_c, q = sc->is_s;
        sc->is_a0 = -atan(c / q);
        sc->is_span = atan((1.0 - c) / q) - sc->is_a0;
        sc->is_norm = q / sc->is_span;
    }
    sc->clamp = p[P_CLAMP];
    sc->p_large = p[P_PLARGE];
    sc->s1 = p[P_S1];
    sc->s2 = p[P_S2];
    sc->s2_image = p[P_S2_IMAGE];
    sc->chain_pixels = p[P_CHAIN_PIXELS];
}

/* ---- counter-based random numbers ------------------------------------- */

#define GOLDEN 0x9E3779B97F4A7C15ULL

static inline uint64_t mix64(uint64_t z)
{
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

/* Key of stream `stream` in domain `domain` for `seed`. */
static inline uint64_t stream_key(uint64_t seed, uint64_t domain, uint64_t stream)
{
    return mix64(mix64(seed ^ mix64(domain)) + (stream + 1) * GOLDEN);
}

/* The `counter`-th uniform number in [0, 1) of the stream with key `key`. */
static inline double uniform(uint64_t key, uint64_t counter)
{
    return (double)(mix64(key + (counter + 1) * GOLDEN) >> 11) * 0x1.0p-53;
}

#define DOMAIN_SAMPLES 0x70697865ULL /* pt, is, pt-clamp: one stream per (pixel, sample) */
#define DOMAIN_BOOT 0x626f6f74ULL    /* mcmc: estimate of b and chain seeds              */
#define DOMAIN_CHAIN 0x636861696eULL /* mcmc: one stream per chain                       */

/* ---- the scene -------------------------------------------------------- */

/* Diffuse radiance D_c(x, y) (before the 2 u2 factor). */
static inline void diffuse(const Scene *sc, double x, double y, double d[3])
{
    double dx = x - sc->lamp_x, dy = y - sc->lamp_y;
    double g = exp(-(dx * dx + dy * dy) * sc->lamp_k);
    double t = 1.0 - y;
    for (int c = 0; c < 3; ++c)
        d[c] = sc->ambient[c] + sc->gradient[c] * t + sc->lamp[c] * g;
}

/* Spatial caustic factor beta + G_spot(x, y) (times k_c gives K_c). */
static inline double caustic_mask(const Scene *sc, double x, double y)
{
    double dx = x - sc->spot_x, dy = y - sc->spot_y;
    return sc->wash + exp(-dx * dx * sc->spot_kx - dy * dy * sc->spot_ky);
}

/* The lobe L(u1), a truncated Cauchy density on [0, 1] (integral exactly 1). */
static inline double lobe(const Scene *sc, double u)
{
    double d = u - sc->lobe_c;
    return sc->lobe_norm / (d * d + sc->lobe_s * sc->lobe_s);
}

/* Full integrand f_c(x, y, u1, u2) = D_c(x, y) 2 u2 + k_c (beta + G) L(u1). */
static inline void integrand(const Scene *sc, double x, double y, double u1, double u2, double f[3])
{
    double d[3];
    diffuse(sc, x, y, d);
    double k = caustic_mask(sc, x, y) * lobe(sc, u1);
    for (int c = 0; c < 3; ++c)
        f[c] = d[c] * 2.0 * u2 + sc->caustic[c] * k;
}

static inline double luminance(const double f[3])
{
    return LUM[0] * f[0] + LUM[1] * f[1] + LUM[2] * f[2];
}

/* ---- Monte Carlo: pt, is, pt-clamp ------------------------------------- */

static void render_mc(const Scene *sc, int alg, double *out, Py_ssize_t w, Py_ssize_t h, Py_ssize_t spp,
                      uint64_t seed)
{
    const double inv_w = 1.0 / (double)w, inv_h = 1.0 / (double)h, inv_spp = 1.0 / (double)spp;
    const double clamp = sc->clamp;
    for (Py_ssize_t j = 0; j < h; ++j) {
        for (Py_ssize_t i = 0; i < w; ++i) {
            uint64_t pix = (uint64_t)(j * w + i);
            double acc[3] = {0.0, 0.0, 0.0};
            for (Py_ssize_t s = 0; s < spp; ++s) {
                uint64_t key = stream_key(seed, DOMAIN_SAMPLES, pix * (uint64_t)spp + (uint64_t)s);
                double x = ((double)i + uniform(key, 0)) * inv_w;
                double y = ((double)j + uniform(key, 1)) * inv_h;
                double u1 = uniform(key, 2);
                double u2 = uniform(key, 3);
                double d[3];
                diffuse(sc, x, y, d);
                double k = caustic_mask(sc, x, y);
                double weight;
                if (alg == ALG_IS) {
                    /* u1 from the truncated Cauchy lobe of width is_s: inverse CDF. */
                    double v = sc->lobe_c + sc->is_s * tan(sc->is_a0 + u1 * sc->is_span);
                    if (v < 0.0) v = 0.0;
                    if (v > 1.0) v = 1.0;
                    double dv = v - sc->lobe_c;
                    double pdf = sc->is_norm / (dv * dv + sc->is_s * sc->is_s);
                    weight = lobe(sc, v) / pdf;
                } else {
                    weight = lobe(sc, u1);
                }
                k *= weight;
                for (int c = 0; c < 3; ++c) {
                    double f = d[c] * 2.0 * u2 + sc->caustic[c] * k;
                    if (alg == ALG_PT_CLAMP && f > clamp) f = clamp;
                    acc[c] += f;
                }
            }
            double *o = out + 3 * pix;
            o[0] = acc[0] * inv_spp;
            o[1] = acc[1] * inv_spp;
            o[2] = acc[2] * inv_spp;
        }
    }
}

/* ---- Markov chain Monte Carlo: PSSMLT-style over the whole image -------- */

typedef struct {
    double x, y, u1, u2;
    double f[3];
    double F;
} State;

static inline void state_eval(const Scene *sc, State *s)
{
    integrand(sc, s->x, s->y, s->u1, s->u2, s->f);
    s->F = luminance(s->f);
}

static inline double wrap01(double v)
{
    if (v >= 1.0) v -= 1.0;
    if (v < 0.0) v += 1.0;
    if (v >= 1.0 || v < 0.0) v = 0.0; /* rounding at the seam */
    return v;
}

/* Kelemen et al. (2002) small step: +-s2 * exp(-ln(s2/s1) xi), wrapped. */
static inline double perturb(double v, double r, double s1, double s2)
{
    double sign = 1.0;
    if (r < 0.5) {
        sign = -1.0;
        r *= 2.0;
    } else {
        r = 2.0 * r - 1.0;
    }
    return wrap01(v + sign * s2 * exp(-log(s2 / s1) * r));
}

static inline void splat(double *out, Py_ssize_t w, Py_ssize_t h, const State *s, double weight)
{
    Py_ssize_t i = (Py_ssize_t)(s->x * (double)w), j = (Py_ssize_t)(s->y * (double)h);
    if (i >= w) i = w - 1;
    if (j >= h) j = h - 1;
    double *o = out + 3 * (j * w + i);
    o[0] += weight * s->f[0];
    o[1] += weight * s->f[1];
    o[2] += weight * s->f[2];
}

static inline void boot_state(const Scene *sc, uint64_t seed, uint64_t index, State *s)
{
    uint64_t key = stream_key(seed, DOMAIN_BOOT, index);
    s->x = uniform(key, 0);
    s->y = uniform(key, 1);
    s->u1 = uniform(key, 2);
    s->u2 = uniform(key, 3);
    state_eval(sc, s);
}

/* Returns 0, or -1 when out of memory. */
static int render_mcmc(const Scene *sc, double *out, Py_ssize_t w, Py_ssize_t h, Py_ssize_t spp, uint64_t seed)
{
    const uint64_t n_pix = (uint64_t)w * (uint64_t)h;
    const uint64_t n_boot = n_pix;
    const uint64_t total = n_pix * (uint64_t)spp;
    double *cdf = (double *)malloc(sizeof(double) * (size_t)n_boot);
    if (!cdf) return -1;

    /* Independent estimate b of the image integral of F = luminance(f). */
    double sum = 0.0;
    for (uint64_t k = 0; k < n_boot; ++k) {
        State s;
        boot_state(sc, seed, k, &s);
        sum += s.F;
        cdf[k] = sum;
    }
    const double b = sum / (double)n_boot;

    uint64_t n_chains = (uint64_t)((double)n_pix / sc->chain_pixels + 0.5);
    if (n_chains < 1) n_chains = 1;
    if (n_chains > total) n_chains = total;
    const double scale = b / (double)spp; /* splat weight: b / (spp F) per unit of f */
    const double s1 = sc->s1, s2 = sc->s2, s2i = sc->s2_image, p_large = sc->p_large;

    memset(out, 0, sizeof(double) * 3 * (size_t)n_pix);
    for (uint64_t chain = 0; chain < n_chains; ++chain) {
        uint64_t key = stream_key(seed, DOMAIN_CHAIN, chain);
        uint64_t ctr = 0;
        uint64_t steps = total / n_chains + (chain < total % n_chains ? 1 : 0);

        /* Start from a bootstrap sample chosen proportionally to F (no start-up bias). */
        double target = uniform(key, ctr++) * sum;
        uint64_t lo = 0, hi = n_boot - 1;
        while (lo < hi) {
            uint64_t mid = lo + (hi - lo) / 2;
            if (cdf[mid] > target) hi = mid; else lo = mid + 1;
        }
        State cur, prop;
        boot_state(sc, seed, lo, &cur);

        for (uint64_t m = 0; m < steps; ++m) {
            if (uniform(key, ctr++) < p_large) {
                prop.x = uniform(key, ctr++);
                prop.y = uniform(key, ctr++);
                prop.u1 = uniform(key, ctr++);
                prop.u2 = uniform(key, ctr++);
            } else {
                prop.x = perturb(cur.x, uniform(key, ctr++), s1, s2i);
                prop.y = perturb(cur.y, uniform(key, ctr++), s1, s2i);
                prop.u1 = perturb(cur.u1, uniform(key, ctr++), s1, s2);
                prop.u2 = perturb(cur.u2, uniform(key, ctr++), s1, s2);
            }
            state_eval(sc, &prop);
            double a = prop.F >= cur.F ? 1.0 : prop.F / cur.F;
            /* Expected-value splatting (Kelemen et al. 2002). */
            if (a > 0.0) splat(out, w, h, &prop, a * scale / prop.F);
            if (a < 1.0) splat(out, w, h, &cur, (1.0 - a) * scale / cur.F);
            if (a >= 1.0 || uniform(key, ctr++) < a) cur = prop;
        }
    }
    free(cdf);
    return 0;
}

/* ---- Python binding --------------------------------------------------- */

PyDoc_STRVAR(render_doc,
             "render(out, algorithm, width, height, spp, seed, params)\n"
             "--\n\n"
             "Fill the writable float64 buffer `out` (height*width*3 values, row-major,\n"
             "RGB last) with one image of the toy scene. `algorithm` is 0 pt, 1 is,\n"
             "2 mcmc, 3 pt-clamp; `params` a float64 buffer of scene constants.\n"
             "Returns None. The GIL is released while rendering.");

static PyObject *py_render(PyObject *self, PyObject *args)
{
    Py_buffer out, par;
    int alg;
    Py_ssize_t w, h, spp;
    unsigned long long seed;
    (void)self;
    if (!PyArg_ParseTuple(args, "w*innnKy*", &out, &alg, &w, &h, &spp, &seed, &par))
        return NULL;
    PyObject *result = NULL;
    if (alg < 0 || alg >= N_ALGORITHMS) {
        PyErr_Format(PyExc_ValueError, "algorithm id must be in [0, %d); got %d", N_ALGORITHMS, alg);
        goto done;
    }
    if (w < 1 || h < 1 || spp < 1) {
        PyErr_SetString(PyExc_ValueError, "width, height and spp must be >= 1");
        goto done;
    }
    if (w > (PY_SSIZE_T_MAX / 24) / h) {
        PyErr_SetString(PyExc_ValueError, "image too large");
        goto done;
    }
    if (out.len != w * h * 3 * (Py_ssize_t)sizeof(double)) {
        PyErr_Format(PyExc_ValueError, "out must hold height*width*3 float64 values (%zd bytes); got %zd bytes",
                     w * h * 3 * (Py_ssize_t)sizeof(double), out.len);
        goto done;
    }
    if (par.len != N_PARAMS * (Py_ssize_t)sizeof(double)) {
        PyErr_Format(PyExc_ValueError, "params must hold %d float64 values; got %zd bytes", N_PARAMS, par.len);
        goto done;
    }
    {
        Scene sc;
        int status = 0;
        scene_init(&sc, (const double *)par.buf);
        double *buf = (double *)out.buf;
        Py_BEGIN_ALLOW_THREADS
        if (alg == ALG_MCMC)
            status = render_mcmc(&sc, buf, w, h, spp, (uint64_t)seed);
        else
            render_mc(&sc, alg, buf, w, h, spp, (uint64_t)seed);
        Py_END_ALLOW_THREADS
        if (status != 0) {
            PyErr_NoMemory();
            goto done;
        }
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&out);
    PyBuffer_Release(&par);
    return result;
}

static PyMethodDef toy_methods[] = {
    {"render", py_render, METH_VARARGS, render_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef toy_module = {
    PyModuleDef_HEAD_INIT, "_toy", "C kernels of the ese-toolkit toy integrator (see ese_toolkit.render.toy).",
    -1, toy_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__toy(void)
{
    PyObject *m = PyModule_Create(&toy_module);
    if (!m) return NULL;
    if (PyModule_AddIntConstant(m, "N_PARAMS", N_PARAMS) < 0 || PyModule_AddIntConstant(m, "N_ALGORITHMS", N_ALGORITHMS) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
