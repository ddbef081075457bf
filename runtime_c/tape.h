/* Tape VM for 2D slices of scalar fields: interval tiles with per-tile tape simplification.
 *
 * A tape is a flat list of instructions in SSA order, built by vdsl/backends/tiles.py from the
 * compiler's linear SSA (vdsl.codegen.ssa.linearise). Slots 0, 1, 2 hold x, y, z; every
 * instruction writes one new slot. vdsl_tape_new takes dense input (instruction i writes slot
 * 3 + i, operands are earlier slots); simplified tapes renumber their slots. Binary operations with one constant operand use
 * an immediate form (the constant in `imm`, rounded to float32 exactly as the LLVM and C
 * backends round it).
 *
 * Rendering (vdsl_tape_render) splits the image into top-level tiles, evaluates the tape with
 * float32 interval arithmetic over each tile, fills tiles whose interval is entirely > 0
 * (inside) or <= 0 (outside), and otherwise drops the min/max branches the interval decides,
 * removes dead code and recurses into sub-tiles with the shorter tape. Leaf tiles are evaluated
 * per pixel in float32, 64 lanes per operation (auto-vectorised by the C compiler).
 *
 * Exactness: float32 round-to-nearest is monotone, so float32 interval bounds computed with
 * the same rounding contain every float32 pointwise value (transcendentals are widened by two
 * ulps); a min/max is pruned only where every pointwise value takes that branch, NaN included
 * (fmin/fmax semantics: a NaN operand yields the other one). The per-pixel values are therefore
 * bit-identical to a brute-force float32 evaluation of the same SSA (contraction off).
 *
 * C99 plus POSIX threads; nothing beyond libm and libpthread.
 */
#ifndef VDSL_TAPE_H
#define VDSL_TAPE_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Opcodes: VDSL_OP_CONST, VDSL_OP_ADD, ..., VDSL_OP_COUNT, generated from the primitive table
 * (python -m vdsl.backends.tiles > runtime_c/tape_ops.h). */
#include "tape_ops.h"

/* One instruction, 16 bytes. `b` is a slot for register-register binaries, else imm is used. */
typedef struct vdsl_tape_ins {
    uint32_t op, out, a;
    union { uint32_t b; float imm; } u;
} vdsl_tape_ins;

typedef struct vdsl_tape {
    int32_t n;        /* instructions */
    int32_t nslots;   /* slots used: 0..nslots-1, each written once */
    int32_t out;      /* slot of the result */
    vdsl_tape_ins *ins;
} vdsl_tape;

/* Statistics of one render (summed over threads). */
#define VDSL_TAPE_MAX_LEVELS 8
typedef struct vdsl_tape_stats {
    int64_t tiles[VDSL_TAPE_MAX_LEVELS];      /* interval evaluations per level */
    int64_t filled_in[VDSL_TAPE_MAX_LEVELS];  /* tiles decided inside */
    int64_t filled_out[VDSL_TAPE_MAX_LEVELS]; /* tiles decided outside */
    int64_t tape_len[VDSL_TAPE_MAX_LEVELS];   /* sum of tape lengths evaluated per level */
    int64_t leaf_pixels;                      /* pixels evaluated pointwise */
    int64_t leaf_ops;                         /* instructions x 64-lane chunks at leaves */
} vdsl_tape_stats;

/* Copies and validates a dense tape (instruction i writes slot 3 + i, operands are earlier
 * slots, known opcodes); dead code is removed. Returns NULL on invalid input or no memory. */
vdsl_tape *vdsl_tape_new(int32_t n, const vdsl_tape_ins *ins, int32_t out);
int32_t vdsl_tape_nslots(const vdsl_tape *t);
void vdsl_tape_free(vdsl_tape *t);
int32_t vdsl_tape_length(const vdsl_tape *t);
int32_t vdsl_tape_out_slot(const vdsl_tape *t);
/* Copies the instructions into dst (capacity vdsl_tape_length). */
void vdsl_tape_copy_out(const vdsl_tape *t, vdsl_tape_ins *dst);

/* Interval of the result over the box [lo, hi]: out[0] <= value <= out[1] for every non-NaN
 * float32 pointwise value; *maybe_nan set when a NaN is possible (NaN is encoded as the whole
 * line [-inf, inf], so a genuine [-inf, inf] reports it too). Returns the number of min/max the
 * box decides, or -2 on no memory. */
int32_t vdsl_tape_interval(const vdsl_tape *t, const float lo[3], const float hi[3], float out[2],
                           int32_t *maybe_nan);

/* The tape simplified for the box [lo, hi] (decided min/max dropped, dead code removed); a new
 * tape the caller frees. NULL on no memory. */
vdsl_tape *vdsl_tape_shorten(const vdsl_tape *t, const float lo[3], const float hi[3]);

/* Pointwise float32 evaluation at n points (xyz interleaved) into out[n]. Returns 0, or -2 on
 * no memory. */
int vdsl_tape_eval(const vdsl_tape *t, int64_t n, const float *xyz, float *out);

/* Renders the slice z = const over the pixel grid (xs[nx] per column, ys[ny] per row):
 * mask[r * nx + c] = 1 where the value at (xs[c], ys[r], z) is > 0, else 0. value (nullable)
 * gets the float32 value at pointwise-evaluated pixels and NaN in filled tiles. sizes: tile
 * edge per level, top first, each dividing the previous (nlevels in 1..8); the last level's
 * tiles are evaluated per pixel. threads >= 1. stats nullable. Returns 0, -1 bad arguments,
 * -2 no memory. */
int vdsl_tape_render(const vdsl_tape *t, int32_t nx, int32_t ny, const float *xs, const float *ys,
                     float z, const int32_t *sizes, int32_t nlevels, int32_t threads,
                     uint8_t *mask, float *value, vdsl_tape_stats *stats);

#ifdef __cplusplus
}
#endif
#endif
