"""Deep shadow map storage on the host: the block-sparse store of every DSM light (the SPARSE1
layout over 8^3-vertex blocks, runtime_c/march.h `dsm_offset`/`dsm_data`), its cube faces and
its statistics. The build itself is runtime_c/dsm.c: vdsl_dsm_build_face in C, the kernels of
kernels/march.cl in OpenCL."""
from __future__ import annotations

import ctypes

import numpy as np

from vdsl.runtime.abi import DSM_BLOCK, SHADOW, DSMFace, RenderParams, RenderStats, host_library


def dsm_lights(params: RenderParams) -> list[int]:
    return [l for l in range(params.num_lights)
            if params.light_shadow[l] == SHADOW["dsm"] and params.dsm_dims[l][0] > 0]


def dsm_block_dims(params: RenderParams, l: int) -> tuple[int, int, int]:
    return tuple(-(-int(n) // DSM_BLOCK) for n in params.dsm_dims[l][:3])


def dsm_store(params: RenderParams, blocks: dict | None = None) -> tuple[np.ndarray, int]:
    """The block-sparse DSM store of every DSM light (runtime_c/march.h, dsm_offset): sets
    params.dsm_offset / dsm_data and returns (store, blocks allocated).  blocks: {light: bool
    array of shape dsm_block_dims, [bi, bj, bk]} of the blocks to allocate; a light not in it
    gets every block.  The store is float32; its index words are int32 (a view)."""
    words, layout = 0, []
    for l in dsm_lights(params):
        nb = dsm_block_dims(params, l)
        mask = None if blocks is None else blocks.get(l)
        mask = np.ones(nb, bool) if mask is None else np.asarray(mask, bool)
        if mask.shape != nb:
            raise ValueError(f"DSM block mask of light {l}: shape {mask.shape}, expected {nb}")
        flat = mask.ravel(order="F")                     # bi fastest, as the C index
        index = np.full(flat.size, -1, np.int32)
        index[flat] = np.arange(int(flat.sum()), dtype=np.int32)
        params.dsm_offset[l] = words
        words += index.size
        params.dsm_data[l] = words
        words += int(flat.sum()) * DSM_BLOCK ** 3
        layout.append((int(params.dsm_offset[l]), index))
        if words >= 2 ** 32:
            raise ValueError("DSMs too large (more than 2^32 words)")
    store = np.zeros(max(words, 1), np.float32)
    iv = store.view(np.int32)
    for off, index in layout:
        iv[off:off + index.size] = index
    return store, sum(int((idx >= 0).sum()) for _, idx in layout)


def dsm_faces(params: RenderParams, l: int) -> list[DSMFace]:
    """The cube faces of light l's DSM build (vdsl_dsm_faces, host C in double)."""
    arr = (DSMFace * 6)()
    n = host_library().vdsl_dsm_faces(ctypes.byref(params), l, arr)
    return [arr[i] for i in range(n)]


def dsm_stats(stats: RenderStats, params: RenderParams, store: np.ndarray, nblocks: int):
    stats.dsm_blocks = nblocks
    stats.dsm_bytes = int(store.nbytes)
    stats.dsm_dense_bytes = 4 * sum(int(np.prod(list(params.dsm_dims[l])[:3]))
                                    for l in dsm_lights(params))
