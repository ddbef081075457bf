/* Tape VM: interval tiles with per-tile tape simplification (see tape.h). */
#define _POSIX_C_SOURCE 200112L
#include "tape.h"

#include <math.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>

#define W 64 /* lanes per pointwise operation */

#if defined(__GNUC__)
#define LIKELY(x) __builtin_expect(!!(x), 1)
#define UNLIKELY(x) __builtin_expect(!!(x), 0)
#define ALIGNED(p) ((float *)__builtin_assume_aligned((p), 64))
#else
#define LIKELY(x) (x)
#define UNLIKELY(x) (x)
#define ALIGNED(p) (p)
#endif

/* register-register binaries (operand b is a slot): 1 */
#define RR_ENTRY(OP) [OP] = 1,
static const uint8_t RR[VDSL_OP_COUNT] = {VDSL_TAPE_RR_OPS(RR_ENTRY)};
#undef RR_ENTRY
static int is_rr(uint32_t op) { return op < VDSL_OP_COUNT && RR[op]; }

static void *aligned_alloc64(size_t bytes) {
    void *p = NULL;
    if (bytes == 0) bytes = 64;
    if (posix_memalign(&p, 64, bytes) != 0) return NULL;
    return p;
}

/* ---- float32 interval arithmetic ------------------------------------------------------------ */

static float down2(float x) { return nextafterf(nextafterf(x, -INFINITY), -INFINITY); }
static float up2(float x) { return nextafterf(nextafterf(x, INFINITY), INFINITY); }
static float fmin2(float a, float b) { return b < a ? b : a; }
static float fmax2(float a, float b) { return b > a ? b : a; }
static int isinf_(float x) { return fabsf(x) == INFINITY; }

/* sin/cos over [lo, hi] (finite, hi - lo < 2 pi): extrema inside give +-1, else the end values
 * of the float32 function, widened by two ulps. phase: position of the maximum (pi/2 for sin). */
static void iv_periodic(float lo, float hi, int is_cos, float *L, float *H) {
    const double twopi = 6.283185307179586476925, pi = 3.14159265358979323846;
    double phase = is_cos ? 0.0 : pi / 2;
    float flo = is_cos ? cosf(lo) : sinf(lo), fhi = is_cos ? cosf(hi) : sinf(hi);
    float rlo = down2(fmin2(flo, fhi)), rhi = up2(fmax2(flo, fhi));
    double kmax = ceil(((double)lo - phase) / twopi);
    double kmin = ceil(((double)lo - phase - pi) / twopi);
    /* a small margin: the extremum test must never miss one */
    if (phase + twopi * kmax <= (double)hi + 1e-6) rhi = 1.0f;
    if (phase + pi + twopi * kmin <= (double)hi + 1e-6) rlo = -1.0f;
    *L = rlo < -1.0f ? -1.0f : rlo;
    *H = rhi > 1.0f ? 1.0f : rhi;
}

/* Intervals are evaluated for K boxes at once (the sub-tiles of a tile), one lane per box:
 * every operation is a short loop over the lanes that the compiler vectorises, so the cost of
 * dispatching an instruction is shared by K boxes. A possible NaN is encoded as the whole line
 * [-inf, inf]: every rule maps a whole operand to a whole result (or, for min/max, whose NaN
 * operand yields the other one, to a sound hull). choice[i] for min/max holds 2 bits per lane,
 * bits 2k..2k+1 for lane k: 0 both live, bit 0 the first operand decides, bit 1 the second (or
 * the immediate) does; both: the operands are the same point. Entries of other operations are
 * left stale. */
#define K 16
typedef struct ivk { float lo[K], hi[K]; } ivk;
#define LANES for (int k = 0; k < K; k++)

/* NaN where the rule may meet inf - inf, 0 * inf, inf / inf: the result is the whole line */
#define WHOLE_WHERE(x) do { const float x_ = (x); if (x_ != x_) { L = -INFINITY; H = INFINITY; } } while (0)
#define PUT o->lo[k] = L; o->hi[k] = H

static void iv_const(ivk *restrict o, float c) {
    LANES { float L = c, H = c; WHOLE_WHERE(c); PUT; }
}
static void iv_copy(ivk *restrict o, const ivk *restrict a) { *o = *a; }
static void iv_add(ivk *restrict o, const ivk *restrict a, const ivk *restrict b) {
    LANES {
        const float la = a->lo[k], ha = a->hi[k], lb = b->lo[k], hb = b->hi[k];
        float L = la + lb, H = ha + hb;
        WHOLE_WHERE((ha + lb) + (la + hb));
        PUT;
    }
}
static void iv_sub(ivk *restrict o, const ivk *restrict a, const ivk *restrict b) {
    LANES {
        const float la = a->lo[k], ha = a->hi[k], lb = b->lo[k], hb = b->hi[k];
        float L = la - hb, H = ha - lb;
        WHOLE_WHERE((la - lb) + (ha - hb));
        PUT;
    }
}
static void iv_addi(ivk *restrict o, const ivk *restrict a, float c) {
    LANES { float L = a->lo[k] + c, H = a->hi[k] + c; WHOLE_WHERE(L + H); PUT; }
}
static void iv_subi(ivk *restrict o, const ivk *restrict a, float c) {
    LANES { float L = a->lo[k] - c, H = a->hi[k] - c; WHOLE_WHERE(L + H); PUT; }
}
static void iv_rsubi(ivk *restrict o, const ivk *restrict a, float c) {
    LANES { float L = c - a->hi[k], H = c - a->lo[k]; WHOLE_WHERE(L + H); PUT; }
}
static void iv_mul(ivk *restrict o, const ivk *restrict a, const ivk *restrict b) {
    LANES {
        const float la = a->lo[k], ha = a->hi[k], lb = b->lo[k], hb = b->hi[k];
        const float p1 = la * lb, p2 = la * hb, p3 = ha * lb, p4 = ha * hb;
        float L = fmin2(fmin2(p1, p2), fmin2(p3, p4)), H = fmax2(fmax2(p1, p2), fmax2(p3, p4));
        /* a 0 * inf corner, or corners of both infinite signs (0 * inf inside the box) */
        WHOLE_WHERE((p1 + p2) + (p3 + p4));
        PUT;
    }
}
static void iv_muli(ivk *restrict o, const ivk *restrict a, float c) {
    LANES {
        const float p1 = a->lo[k] * c, p2 = a->hi[k] * c;
        float L = fmin2(p1, p2), H = fmax2(p1, p2);
        WHOLE_WHERE(p1 + p2);
        PUT;
    }
}
static void iv_div(ivk *restrict o, const ivk *restrict a, const ivk *restrict b) {
    LANES {
        const float la = a->lo[k], ha = a->hi[k], lb = b->lo[k], hb = b->hi[k];
        const float p1 = la / lb, p2 = la / hb, p3 = ha / lb, p4 = ha / hb;
        float L = fmin2(fmin2(p1, p2), fmin2(p3, p4)), H = fmax2(fmax2(p1, p2), fmax2(p3, p4));
        WHOLE_WHERE((p1 + p2) + (p3 + p4));
        if (!(lb > 0 || hb < 0)) { L = -INFINITY; H = INFINITY; } /* the divisor may be 0 or NaN */
        PUT;
    }
}
static void iv_divi(ivk *restrict o, const ivk *restrict a, float c) {
    LANES {
        const float p1 = a->lo[k] / c, p2 = a->hi[k] / c;
        float L = fmin2(p1, p2), H = fmax2(p1, p2);
        WHOLE_WHERE(p1 + p2);
        if (!(c > 0 || c < 0)) { L = -INFINITY; H = INFINITY; }
        PUT;
    }
}
static void iv_rdivi(ivk *restrict o, const ivk *restrict a, float c) {
    LANES {
        const float la = a->lo[k], ha = a->hi[k];
        const float p1 = c / la, p2 = c / ha;
        float L = fmin2(p1, p2), H = fmax2(p1, p2);
        WHOLE_WHERE(p1 + p2);
        if (!(la > 0 || ha < 0)) { L = -INFINITY; H = INFINITY; }
        PUT;
    }
}
/* min/max: an operand is never NaN when its upper (lower) bound is finite: NaN is the whole
 * line. The hull [min(la, lb), min(ha, hb)] is also the chosen operand's own interval. */
static void iv_min(ivk *restrict o, const ivk *restrict a, const ivk *restrict b,
                   uint32_t *restrict ch, uint32_t *restrict acc) {
    uint32_t w = 0;
    LANES {
        const float la = a->lo[k], ha = a->hi[k], lb = b->lo[k], hb = b->hi[k];
        const uint32_t c1 = (uint32_t)(ha <= lb) & (uint32_t)(ha < INFINITY);
        const uint32_t c2 = (uint32_t)(hb <= la) & (uint32_t)(hb < INFINITY);
        w |= (c1 | (c2 << 1)) << (2 * k);
        o->lo[k] = fmin2(la, lb); o->hi[k] = fmin2(ha, hb);
    }
    *ch = w; *acc |= w;
}
static void iv_max(ivk *restrict o, const ivk *restrict a, const ivk *restrict b,
                   uint32_t *restrict ch, uint32_t *restrict acc) {
    uint32_t w = 0;
    LANES {
        const float la = a->lo[k], ha = a->hi[k], lb = b->lo[k], hb = b->hi[k];
        const uint32_t c1 = (uint32_t)(la >= hb) & (uint32_t)(la > -INFINITY);
        const uint32_t c2 = (uint32_t)(lb >= ha) & (uint32_t)(lb > -INFINITY);
        w |= (c1 | (c2 << 1)) << (2 * k);
        o->lo[k] = fmax2(la, lb); o->hi[k] = fmax2(ha, hb);
    }
    *ch = w; *acc |= w;
}
static void iv_mini(ivk *restrict o, const ivk *restrict a, float c,
                    uint32_t *restrict ch, uint32_t *restrict acc) {
    uint32_t w = 0;
    LANES {
        const float la = a->lo[k], ha = a->hi[k];
        const uint32_t c1 = (uint32_t)(ha <= c) & (uint32_t)(ha < INFINITY), c2 = (uint32_t)(c <= la);
        w |= (c1 | (c2 << 1)) << (2 * k);
        o->lo[k] = fmin2(la, c); o->hi[k] = fmin2(ha, c);
    }
    *ch = w; *acc |= w;
}
static void iv_maxi(ivk *restrict o, const ivk *restrict a, float c,
                    uint32_t *restrict ch, uint32_t *restrict acc) {
    uint32_t w = 0;
    LANES {
        const float la = a->lo[k], ha = a->hi[k];
        const uint32_t c1 = (uint32_t)(la >= c) & (uint32_t)(la > -INFINITY), c2 = (uint32_t)(c >= ha);
        w |= (c1 | (c2 << 1)) << (2 * k);
        o->lo[k] = fmax2(la, c); o->hi[k] = fmax2(ha, c);
    }
    *ch = w; *acc |= w;
}
static void iv_neg(ivk *restrict o, const ivk *restrict a) {
    LANES { o->lo[k] = -a->hi[k]; o->hi[k] = -a->lo[k]; }
}
static void iv_square(ivk *restrict o, const ivk *restrict a) {
    LANES {
        const float la = a->lo[k], ha = a->hi[k], l2 = la * la, h2 = ha * ha;
        float L = la >= 0 ? l2 : ha <= 0 ? h2 : 0.0f;
        float H = la >= 0 ? h2 : ha <= 0 ? l2 : fmax2(l2, h2);
        if (la == -INFINITY && ha == INFINITY) L = -INFINITY; /* NaN stays possible */
        PUT;
    }
}
static void iv_sqrt(ivk *restrict o, const ivk *restrict a) {
    LANES {
        const float la = a->lo[k], ha = a->hi[k];
        float L = sqrtf(la > 0 ? la : 0.0f), H = sqrtf(ha > 0 ? ha : 0.0f);
        if (la < 0) { L = -INFINITY; H = INFINITY; }
        PUT;
    }
}
static void iv_abs(ivk *restrict o, const ivk *restrict a) {
    LANES {
        const float la = a->lo[k], ha = a->hi[k];
        float L = la >= 0 ? la : ha <= 0 ? -ha : 0.0f;
        float H = la >= 0 ? ha : ha <= 0 ? -la : fmax2(-la, ha);
        if (la == -INFINITY && ha == INFINITY) L = -INFINITY;
        PUT;
    }
}
/* The primitive table's monotone(lo, hi) rules (tape_ops.h): f non-decreasing on the whole
 * line with values in [lo, hi], so [f(la), f(ha)] widened by two ulps and clipped to [lo, hi]
 * holds every float32 value; the whole line (a possible NaN) stays the whole line. */
#define MONOTONE(OP, EXPR, LO, HI) \
    static float f_##OP(float x) { return EXPR; } \
    static void iv_##OP(ivk *restrict o, const ivk *restrict a) { \
        LANES { \
            const float la = a->lo[k], ha = a->hi[k]; \
            float L = fmax2(down2(f_##OP(la)), LO), H = fmin2(up2(f_##OP(ha)), HI); \
            if (la == -INFINITY && ha == INFINITY) { L = -INFINITY; H = INFINITY; } \
            PUT; \
        } \
    }
VDSL_TAPE_MONOTONE_OPS(MONOTONE)
#undef MONOTONE

static void iv_unary_slow(uint32_t op, ivk *restrict o, const ivk *restrict a) {
    for (int k = 0; k < K; k++) {
        const float la = a->lo[k], ha = a->hi[k];
        float L, H;
        switch (op) {
        case VDSL_OP_LOG:
            if (la < 0) { L = -INFINITY; H = INFINITY; break; }
            L = la == 0 ? -INFINITY : down2(logf(la));
            H = up2(logf(ha));
            break;
        default: /* sin, cos */
            if (isinf_(la) || isinf_(ha)) { L = -INFINITY; H = INFINITY; }
            else if ((double)ha - (double)la >= 6.283185307179586) { L = -1.0f; H = 1.0f; }
            else iv_periodic(la, ha, op == VDSL_OP_COS, &L, &H);
            break;
        }
        PUT;
    }
}
#undef PUT
#undef WHOLE_WHERE

/* Evaluates intervals for K boxes (slots 0..2 of v already hold x, y, z per lane). Bits 2k..2k+1
 * of *acc get non-zero where lane k decided some min/max. */
static void interval_eval(const vdsl_tape_ins *ins, int32_t n, ivk *v, uint32_t *choice,
                          uint32_t *acc) {
    *acc = 0;
    for (int32_t i = 0; i < n; i++) {
        const vdsl_tape_ins I = ins[i];
        ivk *o = v + I.out;
        const ivk *a = v + I.a;
        const float c = I.u.imm;
        uint32_t *ch = choice + i;
        switch (I.op) {
        case VDSL_OP_CONST: iv_const(o, c); break;
        case VDSL_OP_COPY: iv_copy(o, a); break;
        case VDSL_OP_ADD: iv_add(o, a, v + I.u.b); break;
        case VDSL_OP_SUB: iv_sub(o, a, v + I.u.b); break;
        case VDSL_OP_MUL: iv_mul(o, a, v + I.u.b); break;
        case VDSL_OP_DIV: iv_div(o, a, v + I.u.b); break;
        case VDSL_OP_MIN: iv_min(o, a, v + I.u.b, ch, acc); break;
        case VDSL_OP_MAX: iv_max(o, a, v + I.u.b, ch, acc); break;
        case VDSL_OP_ADDI: iv_addi(o, a, c); break;
        case VDSL_OP_SUBI: iv_subi(o, a, c); break;
        case VDSL_OP_RSUBI: iv_rsubi(o, a, c); break;
        case VDSL_OP_MULI: iv_muli(o, a, c); break;
        case VDSL_OP_DIVI: iv_divi(o, a, c); break;
        case VDSL_OP_RDIVI: iv_rdivi(o, a, c); break;
        case VDSL_OP_MINI: iv_mini(o, a, c, ch, acc); break;
        case VDSL_OP_MAXI: iv_maxi(o, a, c, ch, acc); break;
        case VDSL_OP_NEG: iv_neg(o, a); break;
        case VDSL_OP_SQUARE: iv_square(o, a); break;
        case VDSL_OP_SQRT: iv_sqrt(o, a); break;
        case VDSL_OP_ABS: iv_abs(o, a); break;
#define MONOTONE(OP, EXPR, LO, HI) case OP: iv_##OP(o, a); break;
        VDSL_TAPE_MONOTONE_OPS(MONOTONE)
#undef MONOTONE
        default: iv_unary_slow(I.op, o, a); break;
        }
    }
}

/* ---- simplification --------------------------------------------------------------------------- */

static const uint32_t MINMAX_MASK[VDSL_OP_COUNT] = {
    [VDSL_OP_MIN] = 3, [VDSL_OP_MAX] = 3, [VDSL_OP_MINI] = 3, [VDSL_OP_MAXI] = 3};

static int is_minmax(uint32_t op) {
    return op == VDSL_OP_MIN || op == VDSL_OP_MAX || op == VDSL_OP_MINI || op == VDSL_OP_MAXI;
}

/* One backward pass: drops decided min/max (choice, NULL for none) and dead code, renumbering
 * the live slots (map: room for nslots). The new tape is written at the end of dst (capacity n):
 * it is dst + n - (returned length). A decided min/max makes its chosen operand's definition
 * write the min/max's slot; where that operand is used elsewhere too, a copy is emitted. */
static int32_t simplify(const vdsl_tape_ins *ins, int32_t n, int32_t nslots, int32_t out_slot,
                        const uint32_t *choice, int lane, vdsl_tape_ins *dst, int32_t *new_out,
                        int32_t *new_nslots, int32_t *map) {
    /* choice: 2 bits per lane per instruction, this lane's at 2 * lane (NULL: nothing decided) */
    memset(map + 3, 0xff, sizeof(int32_t) * (size_t)(nslots - 3));
    map[0] = 0; map[1] = 1; map[2] = 2;
    int32_t next = 3;
    if (out_slot >= 3) map[out_slot] = next++;
    *new_out = map[out_slot];
    int32_t k = n;
    static const uint32_t zero = 0;
    const uint32_t *chp = choice ? choice : &zero;
    const size_t stride = choice ? 1 : 0;
    const int shift = 2 * lane;
    for (int32_t i = n - 1; i >= 0; i--) {
        const vdsl_tape_ins I = ins[i];
        const int32_t o = map[I.out];
        if (o < 0) continue; /* dead */
        const uint32_t op = I.op;
        /* choice entries of other operations are stale: masked out */
        const uint32_t ch = (chp[(size_t)i * stride] >> shift) & MINMAX_MASK[op];
        if (ch) {
            /* bit 0: the first operand decides (both bits: equal points, either does) */
            if ((ch & 1u) || RR[op]) {
                const uint32_t s = (ch & 1u) ? I.a : I.u.b;
                if (map[s] < 0) { map[s] = o; continue; }
                vdsl_tape_ins *D = &dst[--k];
                D->op = VDSL_OP_COPY; D->out = (uint32_t)o; D->a = (uint32_t)map[s]; D->u.b = 0;
            } else {
                vdsl_tape_ins *D = &dst[--k];
                D->op = VDSL_OP_CONST; D->out = (uint32_t)o; D->a = 0; D->u.imm = I.u.imm;
            }
            continue;
        }
        /* live: map the operands (allocating new slots), without branches */
        const int rr = RR[op];
        const uint32_t sa = I.a, sb = rr ? I.u.b : 0u; /* const has a = 0; slot 0 is mapped */
        int32_t ma = map[sa];
        const int32_t fa = ma < 0;
        ma = fa ? next : ma; next += fa; map[sa] = ma;
        int32_t mb = map[sb];
        const int32_t fb = mb < 0;
        mb = fb ? next : mb; next += fb; map[sb] = mb;
        vdsl_tape_ins *D = &dst[--k];
        D->op = op;
        D->out = (uint32_t)o;
        D->a = (uint32_t)ma;
        D->u.b = rr ? (uint32_t)mb : I.u.b;
    }
#undef GET
    *new_nslots = next;
    return n - k;
}

/* ---- pointwise evaluation, W lanes ---------------------------------------------------------- */

#define PW for (int k = 0; k < W; k++)
#define PW2(name, expr) static void name(float *restrict o, const float *restrict x, \
                                         const float *restrict y) { PW o[k] = (expr); }
#define PWI(name, expr) static void name(float *restrict o, const float *restrict x, float c) \
                                         { PW o[k] = (expr); }
#define PW1(name, expr) static void name(float *restrict o, const float *restrict x) { PW o[k] = (expr); }
PW2(pw_add, x[k] + y[k])
PW2(pw_sub, x[k] - y[k])
PW2(pw_mul, x[k] * y[k])
PW2(pw_div, x[k] / y[k])
/* fmin/fmax: a NaN operand gives the other one */
PW2(pw_min, (y[k] < x[k] || x[k] != x[k]) ? y[k] : x[k])
PW2(pw_max, (y[k] > x[k] || x[k] != x[k]) ? y[k] : x[k])
PWI(pw_addi, x[k] + c)
PWI(pw_subi, x[k] - c)
PWI(pw_rsubi, c - x[k])
PWI(pw_muli, x[k] * c)
PWI(pw_divi, x[k] / c)
PWI(pw_rdivi, c / x[k])
PWI(pw_mini, (c < x[k] || x[k] != x[k]) ? c : x[k])
PWI(pw_maxi, (c > x[k] || x[k] != x[k]) ? c : x[k])
PW1(pw_neg, -x[k])
PW1(pw_square, x[k] * x[k])
PW1(pw_sqrt, sqrtf(x[k]))
PW1(pw_abs, fabsf(x[k]))
PW1(pw_log, logf(x[k]))
PW1(pw_sin, sinf(x[k]))
PW1(pw_cos, cosf(x[k]))
PW1(pw_copy, x[k])
#define MONOTONE(OP, EXPR, LO, HI) PW1(pw_##OP, f_##OP(x[k]))
VDSL_TAPE_MONOTONE_OPS(MONOTONE)
#undef MONOTONE
static void pw_const(float *restrict o, float c) { PW o[k] = c; }

static void leaf_eval(const vdsl_tape_ins *ins, int32_t n, float *v) {
#define SLOT(s) ALIGNED(v + (size_t)(s) * W)
    for (int32_t i = 0; i < n; i++) {
        const vdsl_tape_ins I = ins[i];
        float *o = SLOT(I.out);
        const float *x = SLOT(I.a);
        const float c = I.u.imm;
        switch (I.op) {
        case VDSL_OP_CONST: pw_const(o, c); break;
        case VDSL_OP_ADD: pw_add(o, x, SLOT(I.u.b)); break;
        case VDSL_OP_SUB: pw_sub(o, x, SLOT(I.u.b)); break;
        case VDSL_OP_MUL: pw_mul(o, x, SLOT(I.u.b)); break;
        case VDSL_OP_DIV: pw_div(o, x, SLOT(I.u.b)); break;
        case VDSL_OP_MIN: pw_min(o, x, SLOT(I.u.b)); break;
        case VDSL_OP_MAX: pw_max(o, x, SLOT(I.u.b)); break;
        case VDSL_OP_ADDI: pw_addi(o, x, c); break;
        case VDSL_OP_SUBI: pw_subi(o, x, c); break;
        case VDSL_OP_RSUBI: pw_rsubi(o, x, c); break;
        case VDSL_OP_MULI: pw_muli(o, x, c); break;
        case VDSL_OP_DIVI: pw_divi(o, x, c); break;
        case VDSL_OP_RDIVI: pw_rdivi(o, x, c); break;
        case VDSL_OP_MINI: pw_mini(o, x, c); break;
        case VDSL_OP_MAXI: pw_maxi(o, x, c); break;
        case VDSL_OP_NEG: pw_neg(o, x); break;
        case VDSL_OP_SQUARE: pw_square(o, x); break;
        case VDSL_OP_SQRT: pw_sqrt(o, x); break;
        case VDSL_OP_ABS: pw_abs(o, x); break;
        case VDSL_OP_LOG: pw_log(o, x); break;
        case VDSL_OP_SIN: pw_sin(o, x); break;
        case VDSL_OP_COS: pw_cos(o, x); break;
        case VDSL_OP_COPY: pw_copy(o, x); break;
#define MONOTONE(OP, EXPR, LO, HI) case OP: pw_##OP(o, x); break;
        VDSL_TAPE_MONOTONE_OPS(MONOTONE)
#undef MONOTONE
        default: pw_const(o, NAN); break;
        }
    }
#undef SLOT
}

/* ---- tapes ------------------------------------------------------------------------------------ */

static vdsl_tape *tape_from(const vdsl_tape_ins *ins, int32_t n, int32_t nslots, int32_t out) {
    vdsl_tape *t = (vdsl_tape *)calloc(1, sizeof *t);
    if (!t) return NULL;
    t->ins = (vdsl_tape_ins *)malloc(sizeof(vdsl_tape_ins) * (size_t)(n > 0 ? n : 1));
    if (!t->ins) { free(t); return NULL; }
    if (n > 0) memcpy(t->ins, ins, sizeof(vdsl_tape_ins) * (size_t)n);
    t->n = n; t->nslots = nslots; t->out = out;
    return t;
}

vdsl_tape *vdsl_tape_new(int32_t n, const vdsl_tape_ins *ins, int32_t out) {
    if (n < 0 || out < 0 || out >= 3 + n || (n > 0 && !ins)) return NULL;
    for (int32_t i = 0; i < n; i++) {
        const vdsl_tape_ins *I = &ins[i];
        if (I->op >= VDSL_OP_COUNT || I->out != (uint32_t)(3 + i)) return NULL;
        if (I->op == VDSL_OP_CONST ? I->a != 0 : I->a >= I->out) return NULL;
        if (is_rr(I->op) && I->u.b >= I->out) return NULL;
    }
    vdsl_tape_ins *dst = (vdsl_tape_ins *)malloc(sizeof(vdsl_tape_ins) * (size_t)(n > 0 ? n : 1));
    int32_t *map = (int32_t *)malloc(sizeof(int32_t) * ((size_t)n + 3));
    vdsl_tape *t = NULL;
    if (dst && map) {
        int32_t new_out, ns;
        int32_t m = simplify(ins, n, n + 3, out, NULL, 0, dst, &new_out, &ns, map);
        t = tape_from(dst + n - m, m, ns, new_out);
    }
    free(dst); free(map);
    return t;
}

void vdsl_tape_free(vdsl_tape *t) {
    if (!t) return;
    free(t->ins);
    free(t);
}

int32_t vdsl_tape_length(const vdsl_tape *t) { return t->n; }
int32_t vdsl_tape_nslots(const vdsl_tape *t) { return t->nslots; }
int32_t vdsl_tape_out_slot(const vdsl_tape *t) { return t->out; }
void vdsl_tape_copy_out(const vdsl_tape *t, vdsl_tape_ins *dst) {
    if (t->n > 0) memcpy(dst, t->ins, sizeof(vdsl_tape_ins) * (size_t)t->n);
}

/* ---- per-thread workspace ------------------------------------------------------------------ */

typedef struct ws {
    ivk *iv;                                   /* nslots boxes x K lanes */
    uint32_t *choice[VDSL_TAPE_MAX_LEVELS];    /* per level: n */
    int32_t *map;
    vdsl_tape_ins *lvl[VDSL_TAPE_MAX_LEVELS];  /* per level: the tile's tape */
    float *vals;                               /* nslots x W */
    vdsl_tape_stats st;
} ws;

static void ws_free(ws *w) {
    free(w->iv); free(w->map); free(w->vals);
    for (int l = 0; l < VDSL_TAPE_MAX_LEVELS; l++) { free(w->lvl[l]); free(w->choice[l]); }
    memset(w, 0, sizeof *w);
}

static int ws_init(ws *w, const vdsl_tape *t, int nlevels, int with_vals) {
    memset(w, 0, sizeof *w);
    const size_t ns = (size_t)t->nslots, n = (size_t)(t->n > 0 ? t->n : 1);
    w->iv = (ivk *)aligned_alloc64(sizeof(ivk) * ns);
    w->map = (int32_t *)malloc(sizeof(int32_t) * ns);
    int ok = w->iv && w->map;
    for (int l = 0; l < (nlevels > 0 ? nlevels : 1) && ok; l++) {
        w->choice[l] = (uint32_t *)aligned_alloc64(n * sizeof(uint32_t));
        ok = w->choice[l] != NULL;
        if (ok && nlevels > 0) {
            w->lvl[l] = (vdsl_tape_ins *)malloc(sizeof(vdsl_tape_ins) * n);
            ok = w->lvl[l] != NULL;
        }
    }
    if (ok && with_vals) {
        w->vals = (float *)aligned_alloc64(sizeof(float) * W * ns);
        ok = w->vals != NULL;
    }
    if (!ok) { ws_free(w); return -2; }
    return 0;
}

static void set_box(ws *w, const float lo[3], const float hi[3]) {
    for (int d = 0; d < 3; d++) {
        float l = lo[d], h = hi[d];
        if (l != l || h != h) { l = -INFINITY; h = INFINITY; }
        for (int k = 0; k < K; k++) { w->iv[d].lo[k] = l; w->iv[d].hi[k] = h; }
    }
}

int32_t vdsl_tape_interval(const vdsl_tape *t, const float lo[3], const float hi[3], float out[2],
                           int32_t *maybe_nan) {
    ws w;
    uint32_t acc;
    if (ws_init(&w, t, 0, 0) != 0) return -2;
    set_box(&w, lo, hi);
    interval_eval(t->ins, t->n, w.iv, w.choice[0], &acc);
    out[0] = w.iv[t->out].lo[0]; out[1] = w.iv[t->out].hi[0];
    if (maybe_nan) *maybe_nan = out[0] == -INFINITY && out[1] == INFINITY;
    int32_t d = 0;
    for (int32_t i = 0; i < t->n; i++) d += is_minmax(t->ins[i].op) && (w.choice[0][i] & 3u) != 0;
    ws_free(&w);
    return d;
}

vdsl_tape *vdsl_tape_shorten(const vdsl_tape *t, const float lo[3], const float hi[3]) {
    ws w;
    uint32_t acc;
    if (ws_init(&w, t, 1, 0) != 0) return NULL;
    set_box(&w, lo, hi);
    interval_eval(t->ins, t->n, w.iv, w.choice[0], &acc);
    int32_t new_out, ns;
    int32_t m = simplify(t->ins, t->n, t->nslots, t->out, w.choice[0], 0, w.lvl[0], &new_out, &ns, w.map);
    vdsl_tape *s = tape_from(w.lvl[0] + t->n - m, m, ns, new_out);
    ws_free(&w);
    return s;
}

int vdsl_tape_eval(const vdsl_tape *t, int64_t n, const float *xyz, float *out) {
    float *v = (float *)aligned_alloc64(sizeof(float) * W * (size_t)t->nslots);
    if (!v) return -2;
    for (int64_t p0 = 0; p0 < n; p0 += W) {
        int64_t cnt = n - p0 < W ? n - p0 : W;
        for (int k = 0; k < W; k++) {
            int64_t p = p0 + (k < cnt ? k : cnt - 1);
            v[k] = xyz[3 * p]; v[W + k] = xyz[3 * p + 1]; v[2 * W + k] = xyz[3 * p + 2];
        }
        leaf_eval(t->ins, t->n, v);
        const float *r = v + (size_t)t->out * W;
        for (int64_t k = 0; k < cnt; k++) out[p0 + k] = r[k];
    }
    free(v);
    return 0;
}

/* ---- rendering ---------------------------------------------------------------------------- */

typedef struct render_ctx {
    const vdsl_tape *t;
    int32_t nx, ny, nlevels, ntx, nty;
    const float *xs, *ys;
    float z;
    int32_t sizes[VDSL_TAPE_MAX_LEVELS];
    uint8_t *mask;
    float *value;
    /* top-level tiles: evaluated in batches of K before the threads start */
    int32_t ntop;          /* ambiguous top-level tiles, in `top` */
    int32_t *top;          /* tile index * K + ... : tile index, batch in top_batch */
    uint32_t **top_choice; /* per batch: n */
    int32_t next;          /* next ambiguous top-level tile, taken atomically */
} render_ctx;

static void fill(render_ctx *c, int32_t x0, int32_t y0, int32_t x1, int32_t y1, uint8_t v) {
    for (int32_t r = y0; r < y1; r++) {
        memset(c->mask + (size_t)r * c->nx + x0, v, (size_t)(x1 - x0));
        if (c->value) {
            float *p = c->value + (size_t)r * c->nx;
            for (int32_t q = x0; q < x1; q++) p[q] = NAN;
        }
    }
}

static void range(const float *a, int32_t i0, int32_t i1, float *lo, float *hi) {
    float l = a[i0], h = a[i0];
    for (int32_t i = i0 + 1; i < i1; i++) { l = fmin2(l, a[i]); h = fmax2(h, a[i]); }
    if (l != l || h != h) { l = -INFINITY; h = INFINITY; }
    *lo = l; *hi = h;
}

/* Puts the boxes of up to K tiles (x0, y0, size S, clipped) into lanes 0..cnt-1 of slots 0..2;
 * unused lanes repeat lane 0. */
static void set_lanes(render_ctx *c, ws *w, const int32_t *x0, const int32_t *y0, int cnt, int32_t S) {
    float zl = c->z, zh = c->z;
    if (zl != zl) { zl = -INFINITY; zh = INFINITY; }
    for (int k = 0; k < K; k++) {
        const int j = k < cnt ? k : 0;
        const int32_t x1 = x0[j] + S < c->nx ? x0[j] + S : c->nx, y1 = y0[j] + S < c->ny ? y0[j] + S : c->ny;
        range(c->xs, x0[j], x1, &w->iv[0].lo[k], &w->iv[0].hi[k]);
        range(c->ys, y0[j], y1, &w->iv[1].lo[k], &w->iv[1].hi[k]);
        w->iv[2].lo[k] = zl; w->iv[2].hi[k] = zh;
    }
}

static void leaf_flush(render_ctx *c, ws *w, const vdsl_tape_ins *ins, int32_t n, int32_t out,
                       const int32_t *idx, int cnt) {
    float *v = w->vals;
    for (int k = cnt; k < W; k++) { v[k] = v[cnt - 1]; v[W + k] = v[W + cnt - 1]; v[2 * W + k] = c->z; }
    leaf_eval(ins, n, v);
    const float *res = v + (size_t)out * W;
    for (int k = 0; k < cnt; k++) c->mask[idx[k]] = res[k] > 0.0f;
    if (c->value) for (int k = 0; k < cnt; k++) c->value[idx[k]] = res[k];
    w->st.leaf_ops += n;
}

static void leaf(render_ctx *c, ws *w, const vdsl_tape_ins *ins, int32_t n, int32_t out,
                 int32_t x0, int32_t y0, int32_t x1, int32_t y1) {
    float *v = w->vals;
    int32_t idx[W];
    int cnt = 0;
    for (int32_t r = y0; r < y1; r++) {
        const float yv = c->ys[r];
        for (int32_t q = x0; q < x1; q++) {
            v[cnt] = c->xs[q]; v[W + cnt] = yv; v[2 * W + cnt] = c->z;
            idx[cnt] = r * c->nx + q;
            if (++cnt == W) { leaf_flush(c, w, ins, n, out, idx, cnt); cnt = 0; }
        }
    }
    if (cnt) leaf_flush(c, w, ins, n, out, idx, cnt);
    w->st.leaf_pixels += (int64_t)(x1 - x0) * (y1 - y0);
}

/* A tile at `level` that intervals did not decide, with its own (simplified) tape. */
static void tile(render_ctx *c, ws *w, int level, const vdsl_tape_ins *ins, int32_t n,
                 int32_t nslots, int32_t out, int32_t x0, int32_t y0) {
    const int32_t S = c->sizes[level];
    const int32_t x1 = x0 + S < c->nx ? x0 + S : c->nx, y1 = y0 + S < c->ny ? y0 + S : c->ny;
    if (level + 1 >= c->nlevels) { leaf(c, w, ins, n, out, x0, y0, x1, y1); return; }
    const int32_t s = c->sizes[level + 1];
    int32_t cx0[K], cy0[K];
    int cnt = 0;
    for (int32_t yy = y0; yy < y1; yy += s)
        for (int32_t xx = x0; xx < x1; xx += s) { cx0[cnt] = xx; cy0[cnt] = yy; cnt++; }
    set_lanes(c, w, cx0, cy0, cnt, s);
    uint32_t acc;
    uint32_t *choice = w->choice[level];
    interval_eval(ins, n, w->iv, choice, &acc);
    float L[K], H[K];
    for (int k = 0; k < K; k++) { L[k] = w->iv[out].lo[k]; H[k] = w->iv[out].hi[k]; }
    const int l1 = level + 1;
    w->st.tiles[l1] += cnt;
    w->st.tape_len[l1] += (int64_t)n * cnt;
    for (int j = 0; j < cnt; j++) {
        const int32_t ex = cx0[j] + s < c->nx ? cx0[j] + s : c->nx, ey = cy0[j] + s < c->ny ? cy0[j] + s : c->ny;
        if (L[j] > 0.0f) { fill(c, cx0[j], cy0[j], ex, ey, 1); w->st.filled_in[l1]++; continue; }
        if (H[j] <= 0.0f) { fill(c, cx0[j], cy0[j], ex, ey, 0); w->st.filled_out[l1]++; continue; }
        if ((acc >> (2 * j)) & 3u) {
            int32_t out2, ns2;
            int32_t n2 = simplify(ins, n, nslots, out, choice, j, w->lvl[l1], &out2, &ns2, w->map);
            tile(c, w, l1, w->lvl[l1] + n - n2, n2, ns2, out2, cx0[j], cy0[j]);
        } else {
            tile(c, w, l1, ins, n, nslots, out, cx0[j], cy0[j]);
        }
    }
}

typedef struct worker {
    render_ctx *c;
    ws w;
} worker;

static void *work(void *arg) {
    worker *wk = (worker *)arg;
    render_ctx *c = wk->c;
    ws *w = &wk->w;
    const vdsl_tape *t = c->t;
    for (;;) {
        int32_t i = __atomic_fetch_add(&c->next, 1, __ATOMIC_RELAXED);
        if (i >= c->ntop) break;
        const int32_t tix = c->top[i], batch = tix / K, lane = tix % K;
        const int32_t ty = tix / c->ntx, tx = tix - ty * c->ntx;
        int32_t out2, ns2;
        int32_t n2 = simplify(t->ins, t->n, t->nslots, t->out, c->top_choice[batch], lane, w->lvl[0],
                              &out2, &ns2, w->map);
        tile(c, w, 0, w->lvl[0] + t->n - n2, n2, ns2, out2, tx * c->sizes[0], ty * c->sizes[0]);
    }
    return NULL;
}

int vdsl_tape_render(const vdsl_tape *t, int32_t nx, int32_t ny, const float *xs, const float *ys,
                     float z, const int32_t *sizes, int32_t nlevels, int32_t threads,
                     uint8_t *mask, float *value, vdsl_tape_stats *stats) {
    if (!t || nx <= 0 || ny <= 0 || !xs || !ys || !sizes || !mask || nlevels < 1 ||
        nlevels > VDSL_TAPE_MAX_LEVELS || threads < 1 || (int64_t)nx * ny > INT32_MAX)
        return -1;
    render_ctx c;
    memset(&c, 0, sizeof c);
    c.t = t; c.nx = nx; c.ny = ny; c.xs = xs; c.ys = ys; c.z = z; c.nlevels = nlevels;
    c.mask = mask; c.value = value;
    for (int l = 0; l < nlevels; l++) {
        c.sizes[l] = sizes[l];
        if (sizes[l] < 1) return -1;
        /* at most K sub-tiles per tile: each level divides the previous by at most 4 */
        if (l > 0 && (sizes[l - 1] % sizes[l] != 0 || sizes[l - 1] / sizes[l] > 4)) return -1;
    }
    c.ntx = (nx + sizes[0] - 1) / sizes[0];
    c.nty = (ny + sizes[0] - 1) / sizes[0];
    const int32_t ntiles = c.ntx * c.nty, nbatch = (ntiles + K - 1) / K;
    if (threads > 64) threads = 64;
    worker wk[64];
    int rc = 0, nws = 0;
    for (int i = 0; i < threads; i++) {
        wk[i].c = &c;
        if (ws_init(&wk[i].w, t, nlevels, 1) != 0) { rc = -2; break; }
        nws++;
    }
    c.top = (int32_t *)malloc(sizeof(int32_t) * (size_t)ntiles);
    c.top_choice = (uint32_t **)calloc((size_t)nbatch, sizeof(uint32_t *));
    if (!c.top || !c.top_choice) rc = -2;
    /* top-level tiles, K at a time, in raster order */
    ws *w0 = nws > 0 ? &wk[0].w : NULL;
    for (int32_t b = 0; rc == 0 && b < nbatch; b++) {
        c.top_choice[b] = (uint32_t *)aligned_alloc64((size_t)(t->n > 0 ? t->n : 1) * sizeof(uint32_t));
        if (!c.top_choice[b]) { rc = -2; break; }
        int32_t tx0[K], ty0[K];
        int cnt = 0;
        for (int32_t i = b * K; i < ntiles && cnt < K; i++, cnt++) {
            tx0[cnt] = (i % c.ntx) * sizes[0]; ty0[cnt] = (i / c.ntx) * sizes[0];
        }
        set_lanes(&c, w0, tx0, ty0, cnt, sizes[0]);
        uint32_t acc;
        interval_eval(t->ins, t->n, w0->iv, c.top_choice[b], &acc);
        w0->st.tiles[0] += cnt;
        w0->st.tape_len[0] += (int64_t)t->n * cnt;
        for (int j = 0; j < cnt; j++) {
            const float L = w0->iv[t->out].lo[j], H = w0->iv[t->out].hi[j];
            const int32_t x1 = tx0[j] + sizes[0] < nx ? tx0[j] + sizes[0] : nx;
            const int32_t y1 = ty0[j] + sizes[0] < ny ? ty0[j] + sizes[0] : ny;
            if (L > 0.0f) { fill(&c, tx0[j], ty0[j], x1, y1, 1); w0->st.filled_in[0]++; }
            else if (H <= 0.0f) { fill(&c, tx0[j], ty0[j], x1, y1, 0); w0->st.filled_out[0]++; }
            else c.top[c.ntop++] = b * K + j;
        }
    }
    if (rc == 0) {
        if (threads > c.ntop) threads = c.ntop > 0 ? c.ntop : 1;
        pthread_t tid[64];
        int started = 0;
        for (int i = 1; i < threads; i++) {
            if (pthread_create(&tid[i], NULL, work, &wk[i]) != 0) break;
            started = i;
        }
        work(&wk[0]);
        for (int i = 1; i <= started; i++) pthread_join(tid[i], NULL);
    }
    if (stats) memset(stats, 0, sizeof *stats);
    for (int i = 0; i < nws; i++) {
        if (stats) {
            for (int l = 0; l < VDSL_TAPE_MAX_LEVELS; l++) {
                stats->tiles[l] += wk[i].w.st.tiles[l];
                stats->filled_in[l] += wk[i].w.st.filled_in[l];
                stats->filled_out[l] += wk[i].w.st.filled_out[l];
                stats->tape_len[l] += wk[i].w.st.tape_len[l];
            }
            stats->leaf_pixels += wk[i].w.st.leaf_pixels;
            stats->leaf_ops += wk[i].w.st.leaf_ops;
        }
        ws_free(&wk[i].w);
    }
    if (c.top_choice) for (int32_t b = 0; b < nbatch; b++) free(c.top_choice[b]);
    free(c.top_choice); free(c.top);
    return rc;
}
