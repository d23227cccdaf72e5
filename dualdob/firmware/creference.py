"""Portable C99 reference code emitted into the header (no CMSIS needed).

The text uses the tokens ``PFX`` (upper-case prefix, for macros) and ``pfx`` (lower-case
prefix, for functions and types); :func:`render_reference` substitutes them.

* ``pfx_sos_ref``: the low-roundoff realisation of the sections (``_REF`` arrays, 9
  coefficients and 4 state words per stage; :mod:`dualdob.firmware.realization`),
  computed in ``PFX_REAL`` (``float`` unless defined). The DOB steps use it.
* ``pfx_sos_df2t``: a biquad cascade in transposed direct form II with the CMSIS f32
  layout ``{b0, b1, b2, -a1, -a2}`` and the same operation order as
  ``arm_biquad_cascade_df2T_f32``, in ``PFX_REAL``.
* ``pfx_sos_df1_q31`` / ``pfx_sos_df1_q15``: bit-exact plain-C mirrors of
  ``arm_biquad_cascade_df1_q31`` / ``arm_biquad_cascade_df1_q15`` (64-bit accumulator,
  shift by ``31 - postShift`` / ``15 - postShift``; q31 wraps, q15 saturates). They rely
  on ``>>`` of a negative ``int64_t`` being arithmetic, as on gcc, clang and armcc.
* ``pfx_acc_dob_step`` + ``pfx_acc_dob_update``: the command
  ``u = Ca(.) - [Cfa a_m - (Cfa Ga~) u]`` solved for ``u`` (the direct feedthrough of
  ``Cfa Ga~``), then ``Cfa Ga~`` fed the applied command: the timing of the simulation
  (:mod:`dualdob.sim.kernel`), so ``dualdob verify --discrete`` reports this code.
* ``pfx_pos_dob_step``: ``Cfp d_p = Cfp th_m - (Cfp Gp~) D~ v`` given ``v[k-1]``, with
  ``D~`` a ring buffer of ``PFX_CFP_GP_DELAY_FRAMES`` frames (the simulation's timing too).
"""

from __future__ import annotations

import re

__all__ = ["REFERENCE_C", "render_reference"]

REFERENCE_C = r"""
/* ------------------------------------------------------------------------------------
 * Portable C99 reference implementation (plain C, no CMSIS). Everything below is
 * static inline, so several translation units may include this header.
 *
 * PFX_REAL (defined at the top of this header, default float as on a Cortex-M4F) is the
 * arithmetic type of the floating-point code. The DOB steps run each filter's _REF
 * coefficients: the SAME sections as _SOS/_CMSIS_F32, realised as a delta-form state
 * space with residual carry (docs/firmware.md), which keeps float32 within ~1e-6 of the
 * peak of exact arithmetic even for CFA_GA, whose plant pole pair sits at radius 0.9971.
 * pfx_sos_df2t mirrors arm_biquad_cascade_df2T_f32 on the _CMSIS_F32 arrays (about 1e-4
 * of the peak for such filters in float32).
 * Needs IEEE addition: do not compile with -ffast-math / -fassociative-math.
 * ---------------------------------------------------------------------------------- */
#if defined(__FAST_MATH__)
#error "PFX reference code needs IEEE floating-point addition (TwoSum); remove -ffast-math"
#endif

/* One sample through a cascade in the low-roundoff realisation (_REF arrays, 9 per stage
 * {d, c1, c2, g1, g2, f11, f12, f21, f22}; state 4 per stage {x1, x2, lo1, lo2},
 * zero-initialised; _STATE_REF words):
 *   y = d v + c1 x1 + c2 x2;   x_i += f_i,1 x1 + f_i,2 x2 + g_i v (x = x1, x2 before the update)
 * with each sum x_i + dx_i split exactly into x_i + lo_i (TwoSum) and lo_i added to the
 * next dx_i. */
static inline PFX_REAL pfx_sos_ref(const PFX_REAL *coeffs, int num_stages, PFX_REAL *state, PFX_REAL x)
{
    int k;
    for (k = 0; k < num_stages; ++k) {
        const PFX_REAL *c = coeffs + 9 * k;
        PFX_REAL *s = state + 4 * k;
        PFX_REAL x1 = s[0], x2 = s[1];
        PFX_REAL y = c[0] * x + c[1] * x1 + c[2] * x2;
        PFX_REAL e1 = c[5] * x1 + c[6] * x2 + c[3] * x + s[2];
        PFX_REAL e2 = c[7] * x1 + c[8] * x2 + c[4] * x + s[3];
        PFX_REAL n, z;
        n = x1 + e1; z = n - x1; s[2] = (x1 - (n - z)) + (e1 - z); s[0] = n;
        n = x2 + e2; z = n - x2; s[3] = (x2 - (n - z)) + (e2 - z); s[1] = n;
        x = y;
    }
    return x;
}

/* One sample through a biquad cascade, transposed direct form II, CMSIS f32 layout
 * {b0, b1, b2, -a1, -a2} per stage (same operation order as arm_biquad_cascade_df2T_f32).
 * state: 2 values per stage, zero-initialised. */
static inline PFX_REAL pfx_sos_df2t(const float *coeffs, int num_stages, PFX_REAL *state, PFX_REAL x)
{
    int k;
    for (k = 0; k < num_stages; ++k) {
        const float *c = coeffs + 5 * k;
        PFX_REAL *d = state + 2 * k;
        PFX_REAL y = (PFX_REAL)c[0] * x + d[0];
        d[0] = (PFX_REAL)c[1] * x + d[1];
        d[0] += (PFX_REAL)c[3] * y;
        d[1] = (PFX_REAL)c[2] * x;
        d[1] += (PFX_REAL)c[4] * y;
        x = y;
    }
    return x;
}

/* One sample through a q31 DF1 cascade, bit-exact with arm_biquad_cascade_df1_q31:
 * coeffs {b0, b1, b2, -a1, -a2} in Q31 scaled by 2^-post_shift; state 4 per stage
 * {x[n-1], x[n-2], y[n-1], y[n-2]}; the output wraps on overflow (keep |x| small enough:
 * see the l1 gains in the comment of each filter). */
static inline int32_t pfx_sos_df1_q31(const int32_t *coeffs, int num_stages, int post_shift,
                                      int32_t *state, int32_t x)
{
    int k;
    for (k = 0; k < num_stages; ++k) {
        const int32_t *c = coeffs + 5 * k;
        int32_t *s = state + 4 * k;
        int64_t acc = (int64_t)c[0] * x;
        acc += (int64_t)c[1] * s[0];
        acc += (int64_t)c[2] * s[1];
        acc += (int64_t)c[3] * s[2];
        acc += (int64_t)c[4] * s[3];
        {
            int32_t y = (int32_t)(uint32_t)(uint64_t)(acc >> (31 - post_shift));
            s[1] = s[0];
            s[0] = x;
            s[3] = s[2];
            s[2] = y;
            x = y;
        }
    }
    return x;
}

/* One sample through a q15 DF1 cascade, bit-exact with arm_biquad_cascade_df1_q15:
 * coeffs {b0, 0, b1, b2, -a1, -a2} in Q15 scaled by 2^-post_shift; state 4 per stage;
 * the output saturates to [-32768, 32767]. */
static inline int16_t pfx_sos_df1_q15(const int16_t *coeffs, int num_stages, int post_shift,
                                      int16_t *state, int16_t x)
{
    int k;
    for (k = 0; k < num_stages; ++k) {
        const int16_t *c = coeffs + 6 * k;
        int16_t *s = state + 4 * k;
        int64_t acc = (int64_t)c[0] * x;
        acc += (int64_t)c[2] * s[0];
        acc += (int64_t)c[3] * s[1];
        acc += (int64_t)c[4] * s[2];
        acc += (int64_t)c[5] * s[3];
        acc >>= (15 - post_shift);
        if (acc > 32767) acc = 32767;
        if (acc < -32768) acc = -32768;
        s[1] = s[0];
        s[0] = x;
        s[3] = s[2];
        s[2] = (int16_t)acc;
        x = (int16_t)acc;
    }
    return x;
}

/* Cascade output as an affine function of the input, without advancing the state:
 * pfx_sos_ref(coeffs, n, state, x) would return f + (*g) x. */
static inline PFX_REAL pfx_sos_ref_affine(const PFX_REAL *coeffs, int num_stages, const PFX_REAL *state, PFX_REAL *g)
{
    int k;
    PFX_REAL f = 0, gg = 1;
    for (k = 0; k < num_stages; ++k) {
        const PFX_REAL *c = coeffs + 9 * k;
        const PFX_REAL *s = state + 4 * k;
        f = c[0] * f + c[1] * s[0] + c[2] * s[1];
        gg = c[0] * gg;
    }
    *g = gg;
    return f;
}

/* Acceleration DOB at PFX_CFA_FS_HZ, same timing as the simulation behind 'dualdob verify':
 *   u[k] = Ca(r_a - a_m)[k] - (Cfa a_m)[k] + (Cfa Ga~ u)[k].
 * CFA_GA has a direct feedthrough (b0 products), so this is solved for u[k] exactly:
 *   u[k] = (ca_out - (Cfa a_m)[k] + f) / (1 - g),  (Cfa Ga~ u)[k] = f + g u[k].
 * Per fast sample k:
 *   1. a_m = accelerometer [rad/s^2]; ca_out = Ca (r_a - a_m) [V] (your controller, or
 *      pfx_sos_ref(PFX_CA_REF, ...) when exported with --controllers);
 *   2. u = pfx_acc_dob_step(&s, ca_out, a_m)   [V, before saturation];
 *   3. clip / quantise u for the DAC, write it (held until sample k+1);
 *   4. pfx_acc_dob_update(&s, u_applied)       (feeds the applied command to CFA_GA).
 * Call 2 and 4 exactly once per sample, in this order. */
typedef struct {
    PFX_REAL cfa[PFX_CFA_STATE_REF];
    PFX_REAL cfa_ga[PFX_CFA_GA_STATE_REF];
} pfx_acc_dob_t;

static inline void pfx_acc_dob_init(pfx_acc_dob_t *s)
{
    memset(s, 0, sizeof(*s));
}

static inline PFX_REAL pfx_acc_dob_step(pfx_acc_dob_t *s, PFX_REAL ca_out, PFX_REAL a_m)
{
    PFX_REAL g;
    PFX_REAL y1 = pfx_sos_ref(PFX_CFA_REF, PFX_CFA_NUM_STAGES, s->cfa, a_m);
    PFX_REAL f = pfx_sos_ref_affine(PFX_CFA_GA_REF, PFX_CFA_GA_NUM_STAGES, s->cfa_ga, &g);
    return (ca_out - y1 + f) / ((PFX_REAL)1 - g);
}

static inline void pfx_acc_dob_update(pfx_acc_dob_t *s, PFX_REAL u_applied)
{
    (void)pfx_sos_ref(PFX_CFA_GA_REF, PFX_CFA_GA_NUM_STAGES, s->cfa_ga, u_applied);
}

/* Position DOB at PFX_CFP_FS_HZ: returns Cfp d_p = Cfp th_m - (Cfp Gp~ D~) v [rad/s], the term
 * SUBTRACTED from the position controller's output. Per CCD frame k:
 *   1. th_m = the CCD measurement delivered in frame k [rad] (it already carries the
 *      sensor's latency; do not delay it again);
 *   2. dp = pfx_pos_dob_step(&s, th_m, v_prev), v_prev = v[k-1] [rad/s], the velocity
 *      command of the previous frame (0 in the first frame);
 *   3. v = Cp (th_ref - th_m) - dp [rad/s]; hold v for the fast loop; v_prev = v.
 * CFP_GP is strictly proper (its zero-order-hold model needs one frame), so its input at
 * frame k is v[k-D], D = PFX_CFP_GP_DELAY_FRAMES (the model delay D~): v_prev delayed by
 * D - 1 frames in a ring buffer of D entries (PFX_POS_DOB_RING_LEN words; 1 if D = 0, when
 * the header carries PFX_CFP_GP_ADV_REF = z Cfp Gp~, proper, fed v_prev directly). This is
 * the simulation's timing. */
#if PFX_CFP_GP_DELAY_FRAMES > 0
#define PFX_POS_DOB_RING_LEN (PFX_CFP_GP_DELAY_FRAMES)
#else
#define PFX_POS_DOB_RING_LEN 1
#endif

typedef struct {
    PFX_REAL cfp[PFX_CFP_STATE_REF];
    PFX_REAL cfp_gp[PFX_CFP_GP_STATE_REF];
    PFX_REAL ring[PFX_POS_DOB_RING_LEN];
    unsigned head;
} pfx_pos_dob_t;

static inline void pfx_pos_dob_init(pfx_pos_dob_t *s)
{
    memset(s, 0, sizeof(*s));
}

static inline PFX_REAL pfx_pos_dob_step(pfx_pos_dob_t *s, PFX_REAL th_m, PFX_REAL v_prev)
{
    PFX_REAL y1, y2;
    y1 = pfx_sos_ref(PFX_CFP_REF, PFX_CFP_NUM_STAGES, s->cfp, th_m);
#if PFX_CFP_GP_DELAY_FRAMES > 0
    {
        PFX_REAL v_delayed;
        s->ring[s->head] = v_prev;                                   /* newest: v[k-1] */
        s->head = (s->head + 1u) % (unsigned)PFX_POS_DOB_RING_LEN;
        v_delayed = s->ring[s->head];                                /* oldest: v[k-D] */
        y2 = pfx_sos_ref(PFX_CFP_GP_REF, PFX_CFP_GP_NUM_STAGES, s->cfp_gp, v_delayed);
    }
#else
    y2 = pfx_sos_ref(PFX_CFP_GP_ADV_REF, PFX_CFP_GP_NUM_STAGES, s->cfp_gp, v_prev);
#endif
    return y1 - y2;
}
"""


def render_reference(prefix: str) -> str:
    """The reference code with ``PFX``/``pfx`` replaced by ``prefix`` upper/lower case."""

    text = re.sub(r"\bPFX_", prefix.upper() + "_", REFERENCE_C)
    return re.sub(r"\bpfx_", prefix.lower() + "_", text)
