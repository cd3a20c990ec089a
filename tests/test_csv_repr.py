"""The C writer of the CSV text (``servo_csv_rows`` in scenarios/engine/native/stepping.c) against ``repr``.

Every value must come out as Python's ``repr(float)`` writes it, byte for
byte: the contract between :func:`servo_cosim.scenarios.output.results.csv_rows`
with the library and without it (:func:`~servo_cosim.scenarios.output.results.repr_rows`).
The values: random bit patterns over every exponent, the powers of two and
their neighbours, subnormals, integers up to 2^53 and past it, the
neighbourhoods of the powers of ten, short decimal strings, values halfway
between two doubles, and hypothesis' floats. A longer campaign (about 10^8
random doubles) is ``python tests/repr_campaign.py``, outside the suite.
"""
from fractions import Fraction
import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from servo_cosim.scenarios.engine import stepping
from servo_cosim.scenarios.output import results


@pytest.fixture(scope="module", autouse=True)
def library():
    assert stepping.ensure_built(), "the master's C library could not be built (gcc)"


def c_lines(values):
    """The C writer's text of ``values`` as one column: one string per value."""
    column = np.ascontiguousarray(values, dtype=np.float64).reshape(-1, 1)
    text = stepping.csv_text(column)
    assert text is not None, "the library was not loaded"
    return text.split("\n")[:-1]


def assert_as_repr(values):
    values = np.asarray(values, dtype=np.float64)
    lines = c_lines(values)
    expected = [repr(v) for v in values.tolist()]
    wrong = [(v.view(np.uint64).item(), got, want) for v, got, want in zip(values, lines, expected) if got != want]
    assert len(lines) == len(expected) and wrong[:5] == [], f"{len(wrong)} of {len(expected)} differ"


def with_neighbours(values, ulps=2):
    """``values`` and the doubles up to ``ulps`` steps either side of each (finite ones only)."""
    values = np.asarray(values, dtype=np.float64)
    out = [values]
    up = down = values
    for _ in range(ulps):
        up, down = np.nextafter(up, np.inf), np.nextafter(down, -np.inf)
        out += [up, down]
    everything = np.concatenate(out)
    return everything[np.isfinite(everything)]


def test_the_layout_of_repr():
    cases = [(1e16, "1e+16"), (1e15, "1000000000000000.0"), (0.0001, "0.0001"), (1e-05, "1e-05"),
             (-0.0, "-0.0"), (0.0, "0.0"), (5e-324, "5e-324"), (1.7976931348623157e308, "1.7976931348623157e+308"),
             (1.5, "1.5"), (-123.456, "-123.456"), (1e100, "1e+100"), (1.25e-100, "1.25e-100"),
             (2.0 ** 53, "9007199254740992.0"), (math.inf, "inf"), (-math.inf, "-inf"), (math.nan, "nan"),
             (-math.nan, "nan"), (0.1, "0.1"), (9999999999999998.0, "9999999999999998.0"), (0.3, "0.3"),
             (2.0 / 3.0, "0.6666666666666666"), (123456789012345680.0, "1.2345678901234568e+17")]
    values, texts = zip(*cases)
    assert c_lines(values) == list(texts)
    assert [repr(v) for v in values] == list(texts)  # the table is repr's own


def test_every_nan_is_nan_whatever_its_sign_and_payload():
    patterns = np.array([0x7FF8000000000000, 0xFFF8000000000000, 0x7FF0000000000001, 0xFFFFFFFFFFFFFFFF,
                         0x7FF4000000000000], dtype=np.uint64)
    assert c_lines(patterns.view(np.float64)) == ["nan"] * len(patterns)


def test_random_bit_patterns_over_every_exponent():
    rng = np.random.default_rng(2025)
    assert_as_repr(rng.integers(0, 2 ** 64, size=200_000, dtype=np.uint64).view(np.float64))


def test_every_power_of_two_and_its_neighbours():
    powers = np.ldexp(1.0, np.arange(-1074, 1024))
    assert_as_repr(with_neighbours(np.concatenate([powers, -powers]), ulps=3))


def test_subnormals():
    rng = np.random.default_rng(3)
    fractions = np.concatenate([np.arange(1, 5000, dtype=np.uint64),
                                (1 << 52) - np.arange(1, 5000, dtype=np.uint64),
                                rng.integers(1, 1 << 52, size=40_000, dtype=np.uint64),
                                np.uint64(1) << np.arange(52, dtype=np.uint64)])
    assert_as_repr(fractions.view(np.float64))
    assert_as_repr(-fractions.view(np.float64))


def test_integers_up_to_two_to_the_53_and_around_it():
    rng = np.random.default_rng(5)
    integers = np.concatenate([np.arange(0, 20_000), rng.integers(0, 2 ** 53, size=50_000),
                               2 ** 53 + np.arange(-3000, 3000), rng.integers(2 ** 53, 2 ** 62, size=20_000)])
    assert_as_repr(integers.astype(np.float64))
    assert_as_repr([float(10 ** k + d) for k in range(15, 24) for d in range(-50, 51)])


def test_near_the_powers_of_ten():
    values = [float(f"{lead}e{k}") for lead in ("1", "2.5", "5", "9.999999999999999") for k in range(-324, 309)]
    assert_as_repr(with_neighbours(values, ulps=4))


def test_decimal_strings_of_1_to_17_digits():
    rng = np.random.default_rng(11)
    strings = []
    for digits in range(1, 18):
        mantissas = rng.integers(10 ** (digits - 1), 10 ** digits, size=3000, dtype=np.int64)
        exponents = rng.integers(-330, 310, size=3000)
        strings += [f"{m}e{e}" for m, e in zip(mantissas.tolist(), exponents.tolist())]
    values = np.array([float(s) for s in strings])
    assert_as_repr(values[np.isfinite(values)])


def test_ties():
    rng = np.random.default_rng(13)
    # decimals exactly halfway between two neighbouring doubles (they read as the even one)
    doubles = np.abs(rng.integers(0, 2 ** 63, size=4000, dtype=np.uint64).view(np.float64))
    doubles = doubles[np.isfinite(doubles) & (doubles < 1.7e308)]
    halfway = [(Fraction(a) + Fraction(b)) / 2 for a, b in zip(doubles.tolist(), np.nextafter(doubles, np.inf).tolist())]
    values = [float(h) for h in halfway]
    # doubles whose exact decimals end in 5: k / 2^j
    values += [k / 2.0 ** j for k in range(1, 400, 2) for j in range(1, 60)]
    assert_as_repr(values)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True), min_size=1, max_size=60))
def test_hypothesis_floats(values):
    assert_as_repr(values)


def test_csv_rows_is_the_same_text_with_and_without_the_library(monkeypatch):
    rng = np.random.default_rng(17)
    shapes = [(1, 1), (3, 11), (5001, 11), (40, 1), (7, 200)]
    datas = [rng.standard_normal(shape) * 10.0 ** rng.integers(-320, 300, shape) for shape in shapes]
    datas.append(np.array([[np.nan, np.inf, -np.inf, -0.0, 0.0, 5e-324]]))
    with_library = [results.csv_rows(data) for data in datas]
    assert all(stepping.csv_text(np.ascontiguousarray(data)) is not None for data in datas)  # the C writer ran
    monkeypatch.setattr(stepping, "csv_text", lambda data: None)  # as without the library
    without = [results.csv_rows(data) for data in datas]
    assert with_library == without
    assert without == [results.repr_rows(np.asarray(data)) for data in datas]
    assert without[1] == "".join(",".join(map(repr, row)) + "\n" for row in datas[1].tolist())


def test_csv_rows_takes_any_layout_of_rows():
    data = np.arange(24, dtype=np.float32).reshape(4, 6).T * 0.1  # transposed float32
    assert results.csv_rows(data) == "".join(",".join(map(repr, row)) + "\n" for row in data.astype(float).tolist())
    assert results.csv_rows(np.zeros((0, 3))) == ""


def test_csv_text_refuses_what_is_not_c_contiguous_float64():
    with pytest.raises(ValueError, match="C-contiguous float64"):
        stepping.csv_text(np.zeros((3, 4))[:, ::2])


def test_the_c_writer_refuses_a_buffer_that_may_be_too_short():
    data = np.full((2, 3), -1.2345678901234567e-308)
    stepping.csv_text(data)  # loads the function
    function = stepping._loaded["csv_rows"]
    text = np.zeros(2 * 3 * stepping.REPR_WIDTH, dtype=np.uint8)
    assert function(data.ctypes.data, 2, 3, text.ctypes.data, text.size - 1) == -1
    assert not text.any()  # nothing written
    length = function(data.ctypes.data, 2, 3, text.ctypes.data, text.size)
    assert text[:length].tobytes().decode() == "-1.2345678901234567e-308," * 2 + "-1.2345678901234567e-308\n" \
        + "-1.2345678901234567e-308," * 2 + "-1.2345678901234567e-308\n"
