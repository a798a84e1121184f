"""Known answers for `ParseError`'s position, shown line and caret, and its message cut
(issue 27): the exact text for short, multi-line and long inputs."""

import pytest

from jaxabs import pimachine as pm


def _error(text):
    with pytest.raises(pm.ParseError) as e:
        pm.parse(text)
    return e.value


def test_multi_line_positions_are_one_based_line_and_column():
    e = _error("(do\n  (a x)\n  (b (+ x y)))\n)")      # the stray ')' opens line 4
    assert (e.line, e.column, e.pos) == (4, 1, 27)
    assert str(e) == ("unexpected ')' after the end of the program at line 4, column 1 "
                      "(position 27):\n  )\n  ^")
    e = _error("(accel\n (+ x\n y")                       # `(+` opens at column 3 of line 2
    assert (e.line, e.column, e.pos) == (2, 3, 9)
    assert str(e) == "unclosed `(+` at line 2, column 3 (position 9):\n   (+ x\n    ^"


def test_a_long_line_is_shown_as_a_window_of_100_characters_each_side():
    text = "(accel (+ " + "x " * 150 + "\x01))"                # 313 characters, error at 310
    e = _error(text)
    assert (e.line, e.column, e.pos) == (1, 311, 310)
    head, shown, caret = str(e).split("\n")
    assert head == "symbol '\\x01' is not printable at line 1, column 311 (position 310):"
    assert shown == "  ..." + text[210:]                     # 100 before, the line ends after
    assert caret == "  " + " " * 103 + "^"                   # under the \x01, after the "..."


def test_a_long_message_is_cut_in_the_middle_to_fit_max_message():
    # room for the message: MAX_MESSAGE (500) - 2 x 100 (window) - 70 = 230 characters, so a
    # longer one keeps its first and last 230 // 2 - 3 = 112 around " ... "
    atom = "x" * 2000 + "\x00"
    e = _error(f"(accel {atom})")
    msg = f"symbol {atom!r} is not printable"
    head, shown, caret = str(e).split("\n")
    assert head == msg[:112] + " ... " + msg[-112:] + " at line 1, column 8 (position 7):"
    assert shown == "  (accel " + "x" * 100 + "..."           # position 7 + 100, then cut
    assert caret == "  " + " " * 7 + "^"
    assert len(str(e)) == 387 <= 500
