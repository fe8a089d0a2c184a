"""utm.signing.merkle against the recursive Merkle Tree Hash of RFC 9162 section 2.1.1."""

from __future__ import annotations

import hashlib

import pytest

from utm.signing import merkle


def _mth(leaves: list[bytes]) -> bytes:
    if len(leaves) == 1:
        return hashlib.sha256(b"\x00" + leaves[0]).digest()
    k = 1
    while 2 * k < len(leaves):
        k *= 2
    return hashlib.sha256(b"\x01" + _mth(leaves[:k]) + _mth(leaves[k:])).digest()


def _path(leaves: list[bytes], m: int) -> list[bytes]:
    """PATH(m, D[n]) of RFC 9162 section 2.1.3.1, written from the RFC."""
    n = len(leaves)
    if n == 1:
        return []
    k = 1
    while 2 * k < n:
        k *= 2
    if m < k:
        return [*_path(leaves[:k], m), _mth(leaves[k:])]
    return [*_path(leaves[k:], m - k), _mth(leaves[:k])]


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 7, 8, 9, 13, 16, 17, 31, 33])
def test_root_and_every_proof_are_those_of_rfc_9162(n: int) -> None:
    data = [bytes([k]) * 5 for k in range(n)]
    tree = merkle.levels(merkle.leaf_hashes(b"".join(data), 5))
    root = tree[-1][0]
    assert root == _mth(data)
    for m in range(n):
        proof = merkle.inclusion_proof(tree, m)
        assert proof == _path(data, m)
        leaf = tree[0][m]
        assert merkle.root_from_proof(leaf, m, n, proof) == root
        assert merkle.root_from_proof(leaf, (m + 1) % n, n, proof) != root or n == 1
        assert merkle.root_from_proof(leaf, m, n, proof[:-1]) != root or not proof
    assert merkle.root_from_proof(tree[0][0], n, n, []) is None


def test_bad_input_is_refused() -> None:
    with pytest.raises(ValueError, match="whole number"):
        merkle.leaf_hashes(b"abc", 2)
    with pytest.raises(ValueError, match="at least one leaf"):
        merkle.levels([])
    with pytest.raises(ValueError, match="not in a tree"):
        merkle.inclusion_proof(merkle.levels([b"x" * 32]), 1)
