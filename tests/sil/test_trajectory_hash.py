"""Lockstep SIL is deterministic for a seed, and the fingerprint tool tells flights apart."""

from __future__ import annotations

from tools.trajectory_hash import SQUARE, fingerprint


def test_the_same_seed_flies_the_same_truth_to_the_bit_and_another_seed_does_not():
    first = fingerprint(0, "mocap", SQUARE)
    again = fingerprint(0, "mocap", SQUARE)
    other = fingerprint(1, "mocap", SQUARE)
    assert first == again
    assert first[0] > 5000  # the whole square was flown, tick by tick
    assert other[1] != first[1]
