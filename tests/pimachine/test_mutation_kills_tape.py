"""Known answers for `measure`: the (K, N, S, P, V) a program needs (issue 27)."""

import pytest

from jaxabs import pimachine as pm
from jaxabs.pimachine._tape import measure


@pytest.mark.parametrize("text,want", [
    # K statements; N postfix nodes of the longest; S its deepest stack; P parameters;
    # V most variable leaves of one statement
    ("(accel 1.5)", (1, 1, 1, 1, 0)),                        # no variable: V = 0
    ("(accel (* 1.5 x))", (1, 3, 2, 1, 1)),                  # 1.5 x *
    # x y * 2.0 z sin * +: stack 1 2 1 2 3 3 2 1
    ("(accel (+ (* x y) (* 2.0 (sin z))))", (1, 8, 3, 1, 3)),
    ("(accel (+ x (+ y (+ z w))))", (1, 7, 4, 0, 4)),        # right-nested: x y z w + + +
    ("(accel (+ (+ (+ x y) z) w))", (1, 7, 2, 0, 4)),        # left-nested: x y + z + w +
    # two statements: the maxima over them (5 nodes, depth 3, 3 variables in the first)
    ("(do (a (+ x (* y z))) (b 2.0))", (2, 5, 3, 1, 3)),
])
def test_measure_by_hand(text, want):
    assert measure(pm.parse(text)) == want
