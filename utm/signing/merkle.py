"""Merkle tree hashes and inclusion proofs of RFC 9162 (Certificate Transparency 2.0), section 2.1.

A leaf hashes as ``SHA-256(0x00 || leaf)``, an interior node as
``SHA-256(0x01 || left || right)``; a tree of ``n`` leaves splits at the
largest power of two below ``n``.  Building the levels bottom up, pairing
left to right and carrying an unpaired last node up unchanged, gives that
same tree, so :func:`levels` is the whole tree in ``2n`` hashes and
:func:`inclusion_proof` reads a proof off it.  :func:`root_from_proof` is the
verification algorithm of RFC 9162 section 2.1.3.2.

Written here rather than taken from a package: it is these four functions over
:mod:`hashlib`, and none of the Merkle packages on PyPI is both well kept and
RFC 9162 exact.  The tests check it against a direct recursive MTH.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

__all__ = ["inclusion_proof", "leaf_hashes", "levels", "root_from_proof"]

_sha256 = hashlib.sha256


def leaf_hashes(records: bytes, width: int) -> list[bytes]:
    """``SHA-256(0x00 || record)`` of each ``width``-byte record of ``records``, in order."""
    if width < 1 or len(records) % width:
        raise ValueError(f"records of {len(records)} bytes are not a whole number of {width}-byte leaves")
    view = memoryview(records)
    out = []
    for start in range(0, len(records), width):
        h = _sha256(b"\x00")
        h.update(view[start : start + width])
        out.append(h.digest())
    return out


def levels(leaves: Sequence[bytes]) -> list[list[bytes]]:
    """Every level of the tree over ``leaves`` (already leaf-hashed), leaves first, the root last."""
    if not leaves:
        raise ValueError("a Merkle tree needs at least one leaf")
    out = [list(leaves)]
    level = out[0]
    while len(level) > 1:
        up = [_sha256(b"\x01" + level[k] + level[k + 1]).digest() for k in range(0, len(level) - 1, 2)]
        if len(level) % 2:
            up.append(level[-1])
        out.append(up)
        level = up
    return out


def inclusion_proof(tree: Sequence[Sequence[bytes]], index: int) -> list[bytes]:
    """The audit path of leaf ``index`` in ``tree`` (from :func:`levels`), bottom up."""
    if not 0 <= index < len(tree[0]):
        raise ValueError(f"leaf {index} is not in a tree of {len(tree[0])} leaves")
    path = []
    for level in tree[:-1]:
        sibling = index ^ 1
        if sibling < len(level):
            path.append(level[sibling])
        index //= 2
    return path


def root_from_proof(leaf: bytes, index: int, size: int, proof: Sequence[bytes]) -> bytes | None:
    """The root that leaf hash ``leaf`` at ``index`` of ``size`` leaves and ``proof`` give; ``None`` if malformed.

    RFC 9162 section 2.1.3.2: the caller compares the result with the signed root.
    """
    if not 0 <= index < size:
        return None
    fn, sn = index, size - 1
    r = leaf
    for p in proof:
        if sn == 0:
            return None
        if fn & 1 or fn == sn:
            r = _sha256(b"\x01" + p + r).digest()
            if not fn & 1:
                while fn and not fn & 1:
                    fn >>= 1
                    sn >>= 1
        else:
            r = _sha256(b"\x01" + r + p).digest()
        fn >>= 1
        sn >>= 1
    return r if sn == 0 else None
