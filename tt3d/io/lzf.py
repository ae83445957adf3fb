"""LZF decompression (the codec of PCD ``binary_compressed``), compiled with numba on first
use (reading other files never imports numba)."""

from __future__ import annotations

import numpy as np

_compiled = None


def decompress(data: bytes, size: int) -> bytes:
    """Decompress LZF ``data`` into exactly ``size`` bytes; ValueError if it is corrupt."""
    src = np.frombuffer(data, dtype=np.uint8)
    out = np.empty(size, dtype=np.uint8)
    n = _kernel()(src, out)
    if n < 0:
        raise ValueError("corrupt LZF data")
    if n != size:
        raise ValueError(f"LZF data expands to {n} bytes, header says {size}")
    return out.tobytes()


def _kernel():
    global _compiled
    if _compiled is None:
        from numba import njit

        _compiled = njit(cache=True, nogil=True)(_decompress)
    return _compiled


def _decompress(src, out):
    """The LZF decoder loop (plain Python; ``_kernel`` compiles it): bytes written, or -1
    if ``src`` is corrupt or would overflow ``out``."""
    ip = 0
    op = 0
    n_in = src.shape[0]
    n_out = out.shape[0]
    while ip < n_in:
        ctrl = np.int64(src[ip])
        ip += 1
        if ctrl < 32:
            length = ctrl + 1
            if ip + length > n_in or op + length > n_out:
                return -1
            for k in range(length):
                out[op + k] = src[ip + k]
            ip += length
            op += length
        else:
            length = ctrl >> 5
            ref = op - ((ctrl & 0x1F) << 8) - 1
            if length == 7:
                if ip >= n_in:
                    return -1
                length += np.int64(src[ip])
                ip += 1
            if ip >= n_in:
                return -1
            ref -= np.int64(src[ip])
            ip += 1
            length += 2
            if ref < 0 or op + length > n_out:
                return -1
            for k in range(length):
                out[op + k] = out[ref + k]
            op += length
    return op
