/* Sequential neuron recurrences of lsn_ros, in plain C (no torch headers).
 *
 * lsn_ros/snn/native.py compiles this file once per machine (cc -O3 -ffp-contract=off,
 * under a second) and calls it through ctypes on contiguous CPU tensors. Every kernel is
 * the loop of the Python fast path it replaces (neurons._LIFSeq, srm._SRMFire) with the
 * same floating-point operations in the same order, so results are bitwise equal to it
 * (tested); only the per-step dispatch overhead of ~3 torch ops disappears.
 *
 * Layout: a sequence is (n, w) row-major: n steps of w independent neurons.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#define LSN_KERNELS(T, SUF, FABS)                                                        \
/* LIF forward (eqs. 13/14): v[k] = i[k] + (decay * v[k-1]) * (1 - o[k-1]);            \
 * o[k] = H(v[k] - u_th) = 1 - [v[k] < u_th]. v0, o0: state before step 0. */           \
void lsn_lif_fwd_##SUF(const T *i, const T *v0, const T *o0, T *v, T *o, int64_t n,     \
                        int64_t w, T decay, T u_th) {                                   \
    for (int64_t k = 0; k < n; ++k) {                                                   \
        const T *vp = k ? v + (k - 1) * w : v0;                                         \
        const T *op = k ? o + (k - 1) * w : o0;                                         \
        const T *ik = i + k * w;                                                        \
        T *vk = v + k * w, *ok = o + k * w;                                             \
        for (int64_t j = 0; j < w; ++j) {                                               \
            T x = ik[j] + (decay * vp[j]) * ((T)1 - op[j]);                             \
            vk[j] = x;                                                                  \
            ok[j] = x < u_th ? (T)0 : (T)1;                                             \
        }                                                                               \
    }                                                                                   \
}                                                                                       \
/* LIF BPTT: s = [|v - u_th| < a]; r = 1 - o;                                           \
 * g[k] = gz[k] s (+ gv[k]) + decay (r - v s) g[k+1]. gv may be NULL. */                \
void lsn_lif_bwd_##SUF(const T *v, const T *o, const T *gz, const T *gv, T *gi,         \
                        int64_t n, int64_t w, T decay, T u_th, T a) {                   \
    for (int64_t k = n - 1; k >= 0; --k) {                                              \
        const T *vk = v + k * w, *ok = o + k * w, *gzk = gz + k * w;                    \
        const T *gvk = gv ? gv + k * w : NULL;                                          \
        const T *gn = gi + (k + 1) * w;                                                 \
        T *gk = gi + k * w;                                                             \
        for (int64_t j = 0; j < w; ++j) {                                               \
            T s = FABS(vk[j] - u_th) < a ? (T)1 : (T)0;                                 \
            T acc = gzk[j] * s;                                                         \
            if (gvk) acc += gvk[j];                                                     \
            if (k == n - 1) {                                                           \
                gk[j] = acc;                                                            \
            } else {                                                                    \
                T coef = (-(vk[j] * s) + ((T)1 - ok[j])) * decay;                       \
                gk[j] = acc + coef * gn[j];                                             \
            }                                                                           \
        }                                                                               \
    }                                                                                   \
}                                                                                       \
/* SRM spike + refractory recurrence given the PSP of every step (srm._SRMFire):       \
 * gr = (gr + hr) a_r; u = psp[k] + c_r gr; o = [u >= theta]; hr = hr a_r + o.          \
 * hr, gr: in/out state (w,). */                                                        \
void lsn_srm_fire_##SUF(const T *psp, T *hr, T *gr, T *u, uint8_t *fired, int64_t n,    \
                         int64_t w, T theta, T ar, T cr) {                              \
    for (int64_t k = 0; k < n; ++k) {                                                   \
        const T *pk = psp + k * w;                                                      \
        T *uk = u + k * w;                                                              \
        uint8_t *fk = fired + k * w;                                                    \
        for (int64_t j = 0; j < w; ++j) {                                               \
            T g = (gr[j] + hr[j]) * ar;                                                 \
            gr[j] = g;                                                                  \
            T x = pk[j] + cr * g;                                                       \
            uk[j] = x;                                                                  \
            uint8_t o = x >= theta;                                                     \
            fk[j] = o;                                                                  \
            hr[j] = hr[j] * ar + (T)o;                                                  \
        }                                                                               \
    }                                                                                   \
}

LSN_KERNELS(float, f32, fabsf)
LSN_KERNELS(double, f64, fabs)

int lsn_kernels_version(void) { return 1; }
