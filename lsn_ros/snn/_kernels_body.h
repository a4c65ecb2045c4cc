/* The type-generic kernels of _kernels.c, included there once per type (no include guard).
 *
 * The includer defines, each on one line:
 *   T          the membrane / state type (float or double)
 *   TI, TZ     the LIF input-current and spike types (T, or lsn_bf16 under bf16 autocast)
 *   LOADI, STOREI  TI -> T for a current read, T -> TI for a current gradient written
 *   TOZ, LOADZ     T -> TZ for a spike written, TZ -> T for a spike gradient read
 *                  (LSN_ID, the identity, where the two types are the same)
 *   FABS       |x| in T (fabs / fabsf)
 *   LSN_TAG    the name suffix of this copy (f64, f32, b16b16, b16f32): LSN_FN(f), from
 *              _kernels.c, names this copy's f as f_<tag> (the exported names)
 *   LSN_WITH_SRM  1 to emit the SRM kernels too (T = TI = TZ, float / double only)
 * and this file undefines them all at its end.
 *
 * Layout: a sequence is (n, w) row-major: n steps of w independent neurons.
 */

#if LSN_WITH_SRM

/* SRM spike + refractory recurrence given the PSP of every step (srm._SRMFire):
 * gr = (gr + hr) a_r; u = psp[k] + c_r gr; o = [u >= theta]; hr = hr a_r + o.
 * hr, gr: in/out state (w,). */
void LSN_FN(lsn_srm_fire)(const T *psp, T *hr, T *gr, T *u, uint8_t *fired, int64_t n,
                          int64_t w, T theta, T ar, T cr) {
    for (int64_t k = 0; k < n; ++k) {
        const T *pk = psp + k * w;
        T *uk = u + k * w;
        uint8_t *fk = fired + k * w;
        for (int64_t j = 0; j < w; ++j) {
            T g = (gr[j] + hr[j]) * ar;
            gr[j] = g;
            T x = pk[j] + cr * g;
            uk[j] = x;
            uint8_t o = x >= theta;
            fk[j] = o;
            hr[j] = hr[j] * ar + (T)o;
        }
    }
}

/* One SRM neuron (srm.srm_step on one value) in place on its state (h, g, hr, gr), input
 * *i: g = (g + h) a; h = h a + i; gr = (gr + hr) a_r; u = c g + c_r gr; o = [u >= theta];
 * hr = hr a_r + o. The spike (0 / 1) goes to *o and is returned. Same operations and
 * order as the torch ops of srm_step; every SRM kernel below steps its neurons with it. */
static inline T LSN_FN(lsn_srm_neuron)(const T *i, T *h, T *g, T *hr, T *gr, T *o, T a,
                                       T c, T ar, T cr, T theta) {
    T gj = (*g + *h) * a;
    *g = gj;
    *h = *h * a + *i;
    T grj = (*gr + *hr) * ar;
    *gr = grj;
    T u = c * gj + cr * grj;
    T oj = u >= theta ? (T)1 : (T)0;
    *o = oj;
    *hr = *hr * ar + oj;
    return oj;
}

/* One SRM step of w neurons: lsn_srm_neuron on value j of each row, j ascending. */
static inline void LSN_FN(lsn_srm_layer)(const T *i, T *h, T *g, T *hr, T *gr, T *o,
                                         int64_t w, T a, T c, T ar, T cr, T theta) {
    for (int64_t j = 0; j < w; ++j)
        LSN_FN(lsn_srm_neuron)(i + j, h + j, g + j, hr + j, gr + j, o + j, a, c, ar, cr,
                               theta);
}

/* lsn_srm_layer on rows that do not overlap (the window kernel's own scratch rows): with
 * restrict the loop vectorises. It loops itself rather than call lsn_srm_layer, as GCC
 * keeps no restrict of a caller into a loop it inlines late. */
static inline void LSN_FN(lsn_srm_neurons)(const T *restrict i, T *restrict h,
                                           T *restrict g, T *restrict hr, T *restrict gr,
                                           T *restrict o, int64_t w, T a, T c, T ar, T cr,
                                           T theta) {
    for (int64_t j = 0; j < w; ++j)
        LSN_FN(lsn_srm_neuron)(i + j, h + j, g + j, hr + j, gr + j, o + j, a, c, ar, cr,
                               theta);
}

/* One SRM step (srm.srm_step) in place on the state (h, g, hr, gr), w neurons: the ops of
 * lsn_srm_neuron on each. */
void LSN_FN(lsn_srm_step)(const T *i, T *h, T *g, T *hr, T *gr, T *o, int64_t w, T a, T c,
                          T ar, T cr, T theta) {
    LSN_FN(lsn_srm_layer)(i, h, g, hr, gr, o, w, a, c, ar, cr, theta);
}

/* The LSRM FC branch of Hybrid_SRM_FC given its first layer's input current: two SRM
 * layers (lsn_srm_neuron steps) scanned over S locations visited in `order`, the second
 * fed i2[n, k] = sum_j w2[k, j] z1[n, j] (j ascending). i1: (S, N, H), index order;
 * w2: (K, H); scratch: 5 N H + 4 N K values (state and z1, zeroed here); counts: (N, K),
 * set to the output spike counts over the S locations. */
void LSN_FN(lsn_srm_fc_scan)(const T *i1, const int64_t *order, const T *w2, T *scratch,
                             T *counts, int64_t S, int64_t N, int64_t H, int64_t K, T a,
                             T c, T ar, T cr, T theta) {
    const int64_t w1 = N * H, wk = N * K;
    for (int64_t j = 0; j < 5 * w1 + 4 * wk; ++j) scratch[j] = (T)0;
    for (int64_t j = 0; j < wk; ++j) counts[j] = (T)0;
    T *h1 = scratch, *g1 = h1 + w1, *hr1 = g1 + w1, *gr1 = hr1 + w1, *z1 = gr1 + w1;
    T *h2 = z1 + w1, *g2 = h2 + wk, *hr2 = g2 + wk, *gr2 = hr2 + wk;
    for (int64_t l = 0; l < S; ++l) {
        LSN_FN(lsn_srm_layer)(i1 + order[l] * w1, h1, g1, hr1, gr1, z1, w1, a, c, ar, cr,
                              theta);
        for (int64_t n = 0; n < N; ++n) {
            const T *zn = z1 + n * H;
            for (int64_t k = 0; k < K; ++k) {
                const T *wrow = w2 + k * H;
                T x = (T)0;
                for (int64_t j = 0; j < H; ++j) x += wrow[j] * zn[j];
                int64_t q = n * K + k;
                T oq;
                LSN_FN(lsn_srm_neuron)(&x, h2 + q, g2 + q, hr2 + q, gr2 + q, &oq, a, c, ar,
                                       cr, theta);
                counts[q] += oq;
            }
        }
    }
}

/* dst (h values) = the sum, over m < n in ascending order, of x[m * stride] * w[m h ...]
 * for the nonzero x[m * stride] only (a zero would add 0 * w = +-0: no change for finite
 * w, which the caller checks): one linear map of a spike vector read with a stride. */
static inline void LSN_FN(lsn_sparse_rows)(const T *x, int64_t stride, int64_t n,
                                           const T *w, T *restrict dst, int64_t h) {
    for (int64_t j = 0; j < h; ++j) dst[j] = (T)0;
    for (int64_t m = 0; m < n; ++m) {
        const T v = x[m * stride];
        if (v == (T)0) continue;
        const T *wr = w + m * h;
        for (int64_t j = 0; j < h; ++j) dst[j] += v * wr[j];
    }
}

/* Two SRM layers of one sample scanned over `steps` rows of first-layer current cur
 * (h values a row), visited in `order` (NULL: 0, 1, ...); the second fed
 * sum_j w2[k, j] z1[j] over the hidden neurons that fired, j ascending. cn (k values):
 * set to the output spike counts. Scratch, zeroed here where it is state: st1 (4 h),
 * z1 (h), st2 (4 k), cur2 (k), z2 (k); fired: h int64 values. */
static inline void LSN_FN(lsn_srm_fc_sample_scan)(const T *cur, const int64_t *order,
                                                  int64_t steps, const T *w2, T *st1,
                                                  T *z1, T *st2, T *cur2, T *z2,
                                                  int64_t *fired, T *cn, int64_t h,
                                                  int64_t k, T a, T c, T ar, T cr,
                                                  T theta) {
    for (int64_t j = 0; j < 4 * h; ++j) st1[j] = (T)0;
    for (int64_t j = 0; j < 4 * k; ++j) st2[j] = (T)0;
    for (int64_t q = 0; q < k; ++q) cn[q] = (T)0;
    for (int64_t l = 0; l < steps; ++l) {
        const T *in1 = cur + (order ? order[l] : l) * h;
        LSN_FN(lsn_srm_neurons)(in1, st1, st1 + h, st1 + 2 * h, st1 + 3 * h, z1, h, a, c,
                                ar, cr, theta);
        int64_t nf = 0; /* the hidden neurons that fired, ascending */
        for (int64_t j = 0; j < h; ++j)
            if (__builtin_expect(z1[j] != (T)0, 0)) fired[nf++] = j;
        for (int64_t q = 0; q < k; ++q) {
            const T *wr = w2 + q * h;
            T acc = (T)0;
            for (int64_t f = 0; f < nf; ++f) acc += z1[fired[f]] * wr[fired[f]];
            cur2[q] = acc;
        }
        LSN_FN(lsn_srm_neurons)(cur2, st2, st2 + k, st2 + 2 * k, st2 + 3 * k, z2, k, a, c,
                                ar, cr, theta);
        for (int64_t q = 0; q < k; ++q) cn[q] += z2[q];
    }
}

/* A whole-window decision of Hybrid_SRM_FC (both branches) for N samples, each on its
 * own (a sample's counts do not depend on the others). x: (N, S, T), the (taxel,
 * polarity) sites by T bins; tw1: TSRM fc1 weight transposed (S, H); tw2: (K, H);
 * lw1: LSRM fc1 weight transposed (T, H); lw2: (K, H); order: the S sites' visiting
 * order. c1, c2: (N, K), set to the TSRM output spike counts over the T steps and the
 * LSRM ones over the S locations. Every linear map is an lsn_sparse_rows (the caller
 * checks that the weights are finite); each branch is an lsn_srm_fc_sample_scan, the
 * TSRM along time over the currents of its bins, the LSRM along `order` over those of
 * its sites. scratch: H (S + T + 5) + 6 K values; fired: H int64 values. */
void LSN_FN(lsn_srm_fc_window)(const T *x, const T *tw1, const T *tw2, const T *lw1,
                               const T *lw2, const int64_t *order, T *scratch, T *c1,
                               T *c2, int64_t *fired, int64_t N, int64_t S, int64_t Tn,
                               int64_t H, int64_t K, T a, T c, T ar, T cr, T theta) {
    T *st1 = scratch, *z1 = st1 + 4 * H, *st2 = z1 + H, *cur2 = st2 + 4 * K;
    T *z2 = cur2 + K, *tcur = z2 + K, *lcur = tcur + Tn * H;
    for (int64_t n = 0; n < N; ++n) {
        const T *xn = x + n * S * Tn;
        for (int64_t t = 0; t < Tn; ++t)   /* TSRM: bin t's current, its sites' rows */
            LSN_FN(lsn_sparse_rows)(xn + t, Tn, S, tw1, tcur + t * H, H);
        LSN_FN(lsn_srm_fc_sample_scan)(tcur, NULL, Tn, tw2, st1, z1, st2, cur2, z2, fired,
                                       c1 + n * K, H, K, a, c, ar, cr, theta);
        for (int64_t s = 0; s < S; ++s)    /* LSRM: site s's current, its bins' rows */
            LSN_FN(lsn_sparse_rows)(xn + s * Tn, 1, Tn, lw1, lcur + s * H, H);
        LSN_FN(lsn_srm_fc_sample_scan)(lcur, order, S, lw2, st1, z1, st2, cur2, z2, fired,
                                       c2 + n * K, H, K, a, c, ar, cr, theta);
    }
}

#endif /* LSN_WITH_SRM */

/* LIF over n positions visited in `order` (NULL: 0..n-1), inputs and outputs at their own
 * positions (no permuted copies), membrane in T, input i in TI, spikes o in TZ (16-bit
 * i / o under bf16 autocast: the currents arrive in bf16 and the spikes, 0 / 1, feed a
 * bf16 matmul, so neither needs a cast pass). ld: the stride of every sequence between
 * positions; w <= ld neurons of each row are run, so threads can take disjoint column
 * ranges of one sequence (the neurons are independent). Each kernel below is made of the
 * two steps lsn_lifx_step / lsn_lifx_bstep, so all of them do the same operations in the
 * same order (the recomputed potentials of the checkpointed BPTT are the forward's). */

/* One visited step on w neurons, eqs. 13/14 as the Python loop of neurons._LIFSeq does
 * them: v = i + (decay v_prev) (1 - o_prev); o = 1 - [v < u_th]; o_prev is recomputed
 * from v_prev the same way, or read from o0 at the first visited step (else NULL).
 * o NULL: no spikes written (the BPTT's recompute). v may be vp (one row in place). */
static inline void LSN_FN(lsn_lifx_step)(const TI *i, const T *vp, const T *o0, T *v,
                                         TZ *o, int64_t w, T decay, T u_th) {
    LSN_IVDEP for (int64_t j = 0; j < w; ++j) {
        T op = o0 ? o0[j] : (vp[j] < u_th ? (T)0 : (T)1);
        T x = LOADI(i[j]) + (decay * vp[j]) * ((T)1 - op);
        v[j] = x;
        if (o) o[j] = TOZ(x < u_th ? (T)0 : (T)1);
    }
}

/* One visited step of its BPTT (neurons._LIFSeq._bptt, o recomputed from v):
 * g = gz s (+ gv) + decay ((1 - o) - v s) g_next, s = [|v - u_th| < a]; gn = g_next,
 * NULL at the last visited step; gz, gv may be NULL (zero); g may be gn (in place); gi
 * gets g in TI. */
static inline void LSN_FN(lsn_lifx_bstep)(const T *v, const TZ *gz, const T *gv,
                                          const T *gn, T *g, TI *gi, int64_t w, T decay,
                                          T u_th, T a) {
    LSN_IVDEP for (int64_t j = 0; j < w; ++j) {
        T s = FABS(v[j] - u_th) < a ? (T)1 : (T)0;
        T acc = (gz ? LOADZ(gz[j]) : (T)0) * s;
        if (gv) acc += gv[j];
        T x;
        if (!gn) {
            x = acc;
        } else {
            T ok = v[j] < u_th ? (T)0 : (T)1;
            T coef = (-(v[j] * s) + ((T)1 - ok)) * decay;
            x = acc + coef * gn[j];
        }
        g[j] = x;
        gi[j] = STOREI(x);
    }
}

/* The forward keeping every potential (for lsn_lifx_bwd), at its own position. */
void LSN_FN(lsn_lifx_fwd)(const TI *i, const T *v0, const T *o0, const int64_t *order,
                          T *v, TZ *o, int64_t n, int64_t w, int64_t ld, T decay, T u_th) {
    const T *vp = v0;
    for (int64_t k = 0; k < n; ++k) {
        const int64_t p = order ? order[k] : k;
        LSN_FN(lsn_lifx_step)(i + p * ld, vp, k ? NULL : o0, v + p * ld, o + p * ld, w,
                              decay, u_th);
        vp = v + p * ld;
    }
}

/* Its BPTT in reverse visiting order: g_next is carried in T (`carry`, w values);
 * gfirst = g of the first visited step, in T (the initial state's gradient). gz, gv may
 * be NULL (zero). */
void LSN_FN(lsn_lifx_bwd)(const T *v, const TZ *gz, const T *gv, const int64_t *order,
                          TI *gi, T *gfirst, T *carry, int64_t n, int64_t w, int64_t ld,
                          T decay, T u_th, T a) {
    for (int64_t k = n - 1; k >= 0; --k) {
        const int64_t p = order ? order[k] : k;
        LSN_FN(lsn_lifx_bstep)(v + p * ld, gz ? gz + p * ld : NULL,
                               gv ? gv + p * ld : NULL, k == n - 1 ? NULL : carry,
                               k ? carry : gfirst, gi + p * ld, w, decay, u_th, a);
    }
}

/* The forward of a training step that keeps few potentials (checkpointed BPTT): the
 * potential of each visited step k with k % m == m - 1 (not the last) goes to checkpoint
 * row k / m of `ck`, every other step's to the one row v (in place; it ends as the last
 * visited step's potential, the state). A 16-bit-current layer then writes 2-byte spikes
 * and ~4 / m bytes of potentials a value instead of 2 + 4. m >= n: no checkpoint
 * (inference). */
void LSN_FN(lsn_lifx_fwdc)(const TI *i, const T *v0, const T *o0, const int64_t *order,
                           T *v, T *ck, TZ *o, int64_t n, int64_t w, int64_t ld,
                           int64_t m, T decay, T u_th) {
    const T *vp = v0;
    for (int64_t k = 0; k < n; ++k) {
        const int64_t p = order ? order[k] : k;
        T *vk = (k % m == m - 1 && k < n - 1) ? ck + (k / m) * ld : v;
        LSN_FN(lsn_lifx_step)(i + p * ld, vp, k ? NULL : o0, vk, o + p * ld, w, decay,
                              u_th);
        vp = vk;
    }
}

/* Its BPTT from the currents and the checkpoints: for each block of bw <= B columns and
 * each segment of m visited steps, last segment first, the segment's potentials are
 * recomputed from its checkpoint (v0 / o0 before the first) into `scratch`, then the
 * segment runs the reverse sweep. scratch: (m + 1) B values (the last B: the carry),
 * sized to stay in cache; i, gz and gi are each read or written once, in row chunks of B
 * values. gvl: the gradient of the returned state's potential (the last visited step;
 * NULL: zero). */
void LSN_FN(lsn_lifx_bwdc)(const TI *i, const T *v0, const T *o0, const T *ck,
                           const TZ *gz, const T *gvl, const int64_t *order, TI *gi,
                           T *gfirst, T *scratch, int64_t n, int64_t w, int64_t ld,
                           int64_t m, int64_t B, T decay, T u_th, T a) {
    T *carry = scratch + m * B;
    for (int64_t j0 = 0; j0 < w; j0 += B) {
        const int64_t bw = w - j0 < B ? w - j0 : B;
        for (int64_t k0 = (n - 1) / m * m; k0 >= 0; k0 -= m) {
            const int64_t k1 = k0 + m < n ? k0 + m : n;
            const T *vp = k0 ? ck + (k0 / m - 1) * ld + j0 : v0 + j0;
            for (int64_t k = k0; k < k1; ++k) {
                T *vk = scratch + (k - k0) * bw;
                LSN_FN(lsn_lifx_step)(i + (order ? order[k] : k) * ld + j0, vp,
                                      k ? NULL : o0 + j0, vk, NULL, bw, decay, u_th);
                vp = vk;
            }
            for (int64_t k = k1 - 1; k >= k0; --k) {
                const int64_t p = order ? order[k] : k;
                LSN_FN(lsn_lifx_bstep)(scratch + (k - k0) * bw,
                                       gz ? gz + p * ld + j0 : NULL,
                                       (gvl && k == n - 1) ? gvl + j0 : NULL,
                                       k == n - 1 ? NULL : carry, k ? carry : gfirst + j0,
                                       gi + p * ld + j0, bw, decay, u_th, a);
            }
        }
    }
}

#undef T
#undef TI
#undef TZ
#undef LOADI
#undef TOZ
#undef LOADZ
#undef STOREI
#undef FABS
#undef LSN_TAG
#undef LSN_WITH_SRM
