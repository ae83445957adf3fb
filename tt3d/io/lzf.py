"""LZF (the codec of PCD ``binary_compressed``): liblzf through python-neo-lzf (a C
extension with wheels: 24 ms for a 13.8 MB frame, where numba's cold start costs 0.5 s),
else a decoder and a greedy encoder of our own, compiled with numba on first use (reading or
writing other files never imports either). Both give and take the same format; the tests
check each against the other.

Format (liblzf's): a control byte ``c < 32`` is followed by ``c + 1`` literal bytes; else
``c >> 5`` is the match length - 2 (7: one more length byte follows) and ``(c & 31) << 8``
plus the next byte is the distance - 1 (< 8192) back into the output.
"""

from __future__ import annotations

import numpy as np

_compiled: dict = {}
MAX_OFFSET = 8192
MAX_MATCH = 264  # 2 + 7 + 255


def _liblzf():
    try:
        import lzf
    except ImportError:
        return None
    return lzf


def compress(data: bytes) -> bytes:
    """LZF-compress ``data`` (``decompress(compress(d), len(d)) == d``)."""
    c = _liblzf()
    if c is not None and data:
        out = c.compress(data, len(data) + len(data) // 32 + 16)  # never more than that
        if out is not None:
            return out
    return compress_numba(data)


def compress_numba(data: bytes) -> bytes:
    """Our encoder (greedy, liblzf's format)."""
    src = np.frombuffer(data, dtype=np.uint8)
    out = np.empty(len(src) + len(src) // 32 + 16, dtype=np.uint8)
    n = _jit(_compress)(src, out)
    return out[:n].tobytes()


def _compress(src, out):
    """The LZF encoder loop (plain Python; ``_jit`` compiles it): greedy matches of at
    least 3 bytes found through a hash of the next 3 bytes; bytes written to ``out``."""
    n = src.shape[0]
    table = np.full(1 << 16, -1, np.int64)
    ip = 0
    op = 0
    lit = 0  # literals pending: src[ip - lit:ip]
    while ip < n:
        ref = -1
        if ip + 2 < n:
            key = (np.int64(src[ip]) << 16) | (np.int64(src[ip + 1]) << 8) | np.int64(src[ip + 2])
            h = ((key * 2654435761) & 0xFFFFFFFF) >> 16
            ref = table[h]
            table[h] = ip
        if (ref >= 0 and ip - ref <= MAX_OFFSET and src[ref] == src[ip]
                and src[ref + 1] == src[ip + 1] and src[ref + 2] == src[ip + 2]):
            if lit:
                out[op] = lit - 1
                op += 1
                for k in range(lit):
                    out[op + k] = src[ip - lit + k]
                op += lit
                lit = 0
            longest = min(MAX_MATCH, n - ip)
            m = 3
            while m < longest and src[ref + m] == src[ip + m]:
                m += 1
            off = ip - ref - 1
            length = m - 2
            if length < 7:
                out[op] = (length << 5) | (off >> 8)
                op += 1
            else:
                out[op] = (7 << 5) | (off >> 8)
                out[op + 1] = length - 7
                op += 2
            out[op] = off & 0xFF
            op += 1
            ip += m
        else:
            lit += 1
            ip += 1
            if lit == 32:
                out[op] = 31
                op += 1
                for k in range(32):
                    out[op + k] = src[ip - 32 + k]
                op += 32
                lit = 0
    if lit:
        out[op] = lit - 1
        op += 1
        for k in range(lit):
            out[op + k] = src[n - lit + k]
        op += lit
    return op


def decompress(data: bytes, size: int) -> bytes:
    """Decompress LZF ``data`` into exactly ``size`` bytes; ValueError if it is corrupt."""
    c = _liblzf()
    if c is not None and size > 0:
        out = c.decompress(data, size + 1)  # room for one byte more: a longer stream shows
        if out is None:
            raise ValueError("corrupt LZF data (or more than the header says)")
        if len(out) != size:
            raise ValueError(f"LZF data expands to {len(out)} bytes, header says {size}")
        return out
    return decompress_numba(data, size)


def decompress_numba(data: bytes, size: int) -> bytes:
    """Our decoder."""
    src = np.frombuffer(data, dtype=np.uint8)
    out = np.empty(size, dtype=np.uint8)
    n = _jit(_decompress)(src, out)
    if n < 0:
        raise ValueError("corrupt LZF data")
    if n != size:
        raise ValueError(f"LZF data expands to {n} bytes, header says {size}")
    return out.tobytes()


def _jit(fn):
    """``fn`` compiled by numba, once per process (numba is imported only here)."""
    if fn not in _compiled:
        from numba import njit

        _compiled[fn] = njit(cache=True, nogil=True)(fn)
    return _compiled[fn]


def _decompress(src, out):
    """The LZF decoder loop (plain Python; ``_jit`` compiles it): bytes written, or -1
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
