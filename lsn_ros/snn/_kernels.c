/* Sequential neuron recurrences of lsn_ros, in plain C (no torch headers).
 *
 * lsn_ros/snn/native.py compiles this file once per machine (cc -O3 -ffp-contract=off,
 * under a second) and calls it through ctypes on contiguous CPU tensors. Every kernel is
 * the loop of the Python fast path it replaces (neurons._LIFSeq, srm._SRMFire) with the
 * same floating-point operations in the same order, so results are bitwise equal to it
 * (tested); only the per-step dispatch overhead of ~3 torch ops disappears.
 *
 * The kernels are written once, type-generic, in _kernels_body.h; this file includes it
 * once per (membrane, current, spike) type combination, each copy's names suffixed by its
 * tag (lsn_srm_step_f32, lsn_lifx_fwd_b16b16, ...).
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>

/* bfloat16 as torch stores it (the high half of a float32); to bf16 by round to nearest
 * even, as c10::BFloat16 does for every non-NaN value. */
typedef uint16_t lsn_bf16;
static inline float lsn_from_bf16(lsn_bf16 b) {
    union { uint32_t u; float f; } c;
    c.u = (uint32_t)b << 16;
    return c.f;
}
static inline lsn_bf16 lsn_to_bf16(float f) {
    union { uint32_t u; float f; } c;
    c.f = f;
    if (f != f) return (lsn_bf16)0x7FC0;
    return (lsn_bf16)((c.u + (((c.u >> 16) & 1u) + 0x7FFFu)) >> 16);
}
#define LSN_ID(x) (x)
/* The LIF loops over neurons j touch value j of each row only, some rows in place (the
 * one-row potential of a forward without history, the BPTT carry). Without this hint the
 * compiler's runtime alias check sees those rows overlap and takes the scalar loop. */
#if defined(__clang__)
#define LSN_IVDEP _Pragma("clang loop vectorize(assume_safety)")
#elif defined(__GNUC__)
#define LSN_IVDEP _Pragma("GCC ivdep")
#else
#define LSN_IVDEP
#endif
/* f_<LSN_TAG>: the name of the copy of f being included */
#define LSN_CAT_(f, tag) f##_##tag
#define LSN_CAT(f, tag) LSN_CAT_(f, tag)
#define LSN_FN(f) LSN_CAT(f, LSN_TAG)

/* float32 and float64 throughout: the SRM kernels and the LIF ones */
#define T float
#define TI float
#define TZ float
#define LOADI LSN_ID
#define TOZ LSN_ID
#define LOADZ LSN_ID
#define STOREI LSN_ID
#define FABS fabsf
#define LSN_TAG f32
#define LSN_WITH_SRM 1
#include "_kernels_body.h"

#define T double
#define TI double
#define TZ double
#define LOADI LSN_ID
#define TOZ LSN_ID
#define LOADZ LSN_ID
#define STOREI LSN_ID
#define FABS fabs
#define LSN_TAG f64
#define LSN_WITH_SRM 1
#include "_kernels_body.h"

/* LIF under bf16 autocast: float32 membrane, bf16 currents, bf16 spikes */
#define T float
#define TI lsn_bf16
#define TZ lsn_bf16
#define LOADI lsn_from_bf16
#define TOZ lsn_to_bf16
#define LOADZ lsn_from_bf16
#define STOREI lsn_to_bf16
#define FABS fabsf
#define LSN_TAG b16b16
#define LSN_WITH_SRM 0
#include "_kernels_body.h"

/* ... and float32 spikes */
#define T float
#define TI lsn_bf16
#define TZ float
#define LOADI lsn_from_bf16
#define TOZ LSN_ID
#define LOADZ LSN_ID
#define STOREI lsn_to_bf16
#define FABS fabsf
#define LSN_TAG b16f32
#define LSN_WITH_SRM 0
#include "_kernels_body.h"

int lsn_kernels_version(void) { return 8; }
