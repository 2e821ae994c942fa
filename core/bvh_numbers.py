"""The motion table's numbers in bulk: read from and written to text, vectorized.

A BVH take is mostly numbers (100,000 frames of 96 channels are 9.6 million of them),
so both directions work on the bytes as numpy arrays instead of one Python string per
number:

* ``read_lines`` finds the tokens (runs of non-whitespace), groups them by shape (length,
  sign, position of the decimal point) and turns each group's digits into integers with
  one matrix product: ``value = sign * (digits . 10^k) / 10^decimals``. The integer has
  at most 15 digits, so it and the power of ten are exact doubles and the division is the
  correctly rounded value of the decimal, bit for bit what ``float()`` gives. Tokens of
  another shape (exponents, ``nan``) go through ``float()`` one by one.
* ``format_rows`` writes ``%.Nf`` numbers (trailing zeros trimmed for ``%.Nf~``) from
  ``rint(|v| 10^N)``, digit columns by integer division, a mask dropping the leading and
  trimmed characters; values within rounding of a tie, too large, not finite, or in a
  ``%g`` column are formatted by Python, so the text equals ``core.bvh``'s rules exactly.

Both work through the data in pieces of about 4 MB, so their temporaries stay small.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

CHUNK_BYTES = 1 << 22  # text per piece read
CHUNK_VALUES = 1 << 18  # numbers per piece written
MAX_DIGITS = 15  # digits of a number read exactly by the matrix product
MAX_TOKEN = 16  # longest token read by the matrix product (longer: float())
FALLBACK_FORMAT = "%.6f"
_FIXED = re.compile(r"%\.(\d+)f(~?)")
_POW10 = 10.0 ** np.arange(23)
_POW10_INT = 10 ** np.arange(19, dtype=np.int64)
_EXACT_LIMIT = 2.0**50  # |v| 10^N below this: rint(|v| 10^N) is the %.Nf digits
# Python's whitespace among ASCII control characters (str.split splits on these)
_SPACE_CODES = (9, 10, 11, 12, 13, 28, 29, 30, 31, 32)
_NOT_SPACE = np.setdiff1d(np.arange(32), _SPACE_CODES)


@dataclass(frozen=True)
class NumberLines:
    """Every number of a text and the lines they sit on (lines end at ``\\n``).

    ``values`` (T,) float64 in text order; per line (L,): ``counts`` numbers on it,
    ``starts`` and ``stops`` byte offsets of its text (``stops`` before ``\\r\\n`` or
    ``\\n``), ``crlf`` whether it ends with ``\\r\\n``. Every line but the last ends with
    a line end (after a final line end comes an empty last line, as ``str.split`` of the
    text at line ends gives).
    """

    values: np.ndarray
    counts: np.ndarray
    starts: np.ndarray
    stops: np.ndarray
    crlf: np.ndarray


def _plain_text(data: bytes) -> bool:
    """Whether ``data`` is ASCII (the control characters are checked per piece)."""
    return data.isascii()


def _plain_piece(chars: np.ndarray) -> bool:
    """Whether the piece's control characters are all Python whitespace and every
    ``\\r`` starts a ``\\r\\n``: the text ``read_lines`` reads exactly as ``str.split``
    and ``float`` would (lone ``\\r`` line ends are the exact reader's)."""
    control = chars[chars < 32]
    if np.any(np.bincount(control, minlength=32)[_NOT_SPACE]):
        return False
    returns = np.flatnonzero(chars == 13)
    return bool(np.all(chars[returns + 1] == 10))


def read_lines(data: bytes) -> NumberLines | None:
    """The numbers and lines of ``data``; None when it is not plain text (see
    ``_plain_text``) or holds a token ``float()`` refuses: the caller's exact reader then
    says what is wrong, with its line."""
    if not _plain_text(data):
        return None
    parts = []
    position = 0
    while position < len(data):
        stop = data.find(b"\n", position + CHUNK_BYTES)
        stop = len(data) if stop < 0 else stop + 1
        part = _read_piece(data, position, stop)
        if part is None:
            return None
        parts.append(part)
        position = stop
    if not parts or data.endswith(b"\n"):  # the (empty) line after the last line end
        end = np.array([len(data)])
        parts.append((np.zeros(0), np.zeros(1, np.int64), end, end, np.zeros(1, bool)))
    values, counts, starts, stops, crlf = (np.concatenate(column) for column in zip(*parts))
    return NumberLines(values, counts, starts, stops, crlf)


def _read_piece(data: bytes, begin: int, end: int):
    """Numbers and lines of ``data[begin:end]`` (whole lines); None on a bad token."""
    pad = MAX_TOKEN
    buffer = b" " * pad + data[begin:end] + b" " * pad
    chars = np.frombuffer(buffer, np.uint8)
    if not _plain_piece(chars):
        return None
    space = chars <= 32
    edges = np.flatnonzero(space[1:] != space[:-1])  # space->token, token->space, ...
    token_starts, token_ends = edges[0::2] + 1, edges[1::2]
    values = _token_values(buffer, chars, token_starts, token_ends)
    if values is None:
        return None
    newlines = np.flatnonzero(chars == 10)
    line_starts = np.concatenate(([pad], newlines + 1))
    line_stops = np.concatenate((newlines, [len(chars) - pad]))
    if len(newlines) and newlines[-1] == len(chars) - pad - 1:  # the piece ends a line
        line_starts, line_stops = line_starts[:-1], line_stops[:-1]
    crlf = np.zeros(len(line_starts), bool)
    crlf[: len(newlines)] = chars[np.maximum(newlines - 1, 0)] == 13
    line_stops = line_stops - crlf
    bounds = np.searchsorted(token_starts, np.append(line_starts, len(chars)))
    offset = begin - pad
    return values, np.diff(bounds), line_starts + offset, line_stops + offset, crlf


def _token_values(buffer: bytes, chars: np.ndarray, starts: np.ndarray,
                  ends: np.ndarray) -> np.ndarray | None:
    """Values (T,) of the tokens ``chars[starts[i]:ends[i] + 1]``."""
    count = len(starts)
    lengths = ends - starts + 1
    dots = np.flatnonzero(chars == 46)
    if len(dots) == count and np.all((dots > starts - 1) & (dots <= ends)):
        dot_count = np.ones(count, np.int64)  # one point in every token (the usual file)
        decimals = ends - dots
    else:
        owner = np.searchsorted(starts, dots, side="right") - 1
        inside = (owner >= 0) & (dots <= ends[np.maximum(owner, 0)])
        dots, owner = dots[inside], owner[inside]
        dot_count = np.bincount(owner, minlength=count)
        decimals = np.zeros(count, np.int64)
        decimals[owner] = ends[owner] - dots
    first = chars[starts]
    sign = (first == 45) + 2 * (first == 43)  # none, "-", "+"
    has_dot = dot_count == 1
    digits = lengths - (sign > 0) - has_dot
    regular = (dot_count <= 1) & (lengths <= MAX_TOKEN) & (digits >= 1) & \
        (digits <= MAX_DIGITS)
    # shape of a regular token: length, sign, decimal point, decimals
    shape = ((lengths * 3 + sign) * 2 + has_dot) * 32 + decimals
    shape = np.where(regular, shape, 0).astype(np.int16)
    values = np.empty(count)
    order = np.argsort(shape, kind="stable")
    sizes = np.bincount(shape)
    rows = np.lib.stride_tricks.as_strided(chars, (len(chars) - MAX_TOKEN + 1, MAX_TOKEN),
                                           (1, 1))
    done = int(sizes[0])
    odd = list(order[:done])
    for key in np.flatnonzero(sizes[1:]) + 1:
        members = order[done:done + sizes[key]]
        done += int(sizes[key])
        length, sign = divmod(key // 64, 3)
        dot, places = (key // 32) % 2, key % 32
        columns = [c for c in range(int(sign > 0), length)
                   if not (dot and c == length - 1 - places)]
        digit = rows[starts[members]][:, columns] - np.uint8(48)
        good = np.all(digit < 10, axis=1)
        weights = 10.0 ** np.arange(len(columns) - 1, -1, -1)
        group = (digit.astype(np.float64) @ weights) / _POW10[places]
        values[members] = -group if sign == 1 else group  # "-0.0" is -0.0
        odd += list(members[~good])
    for index in odd:
        try:
            values[index] = float(buffer[starts[index]:ends[index] + 1])
        except ValueError:
            return None
    return values


# --- writing --------------------------------------------------------------------------


def _fixed(fmt: str) -> tuple[int, bool] | None:
    """(decimals, trimmed) of a ``%.Nf`` or ``%.Nf~`` format, else None."""
    match = _FIXED.fullmatch(fmt)
    return (int(match.group(1)), bool(match.group(2))) if match else None


def apply_format(fmt: str, value: float) -> str:
    """printf ``fmt`` of ``value``; a trailing "~" trims trailing zeros (keeps one
    decimal)."""
    if fmt.endswith("~"):
        text = fmt[:-1] % value
        if "." in text and "e" not in text:
            text = text.rstrip("0")
            if text.endswith("."):
                text += "0"
        return text
    return fmt % value


def fallback_text(value: float, fmt: str) -> str:
    """``value`` in "%.6f", trailing zeros trimmed down to the decimals ``fmt`` uses."""
    text = FALLBACK_FORMAT % value
    fixed = _fixed(fmt)
    keep = 1 if (fixed is None or fixed[1]) else fixed[0]
    if keep < 6:
        head, tail = text.split(".")
        tail = tail.rstrip("0")
        tail = tail + "0" * max(keep - len(tail), 0)
        text = f"{head}.{tail}" if tail else head
    return text


def format_one(value: float, fmt: str) -> str:
    """The text of one value in ``fmt``, or its ``fallback_text`` when that text would
    not read back as the same number."""
    text = apply_format(fmt, value)
    try:
        same = float(text) == value
    except ValueError:
        same = False
    return text if same else fallback_text(value, fmt)


def format_rows(motion: np.ndarray, formats, line_suffix: str, newline: str,
                final_newline: bool) -> bytes:
    """Motion lines (N, C): each value by ``format_one`` in its column's format, values
    separated by one space, each line ended by ``line_suffix + newline`` (the last one
    by ``line_suffix`` alone unless ``final_newline``)."""
    motion = np.asarray(motion, dtype=np.float64)
    rows, columns = motion.shape
    formats = list(formats)
    if rows == 0 or columns == 0:
        return b""
    block = max(1, CHUNK_VALUES // columns)
    ending = (line_suffix + newline).encode("utf-8")
    pieces = []
    for first in range(0, rows, block):
        last = min(rows, first + block)
        end = ending if (last < rows or final_newline) else line_suffix.encode("utf-8")
        pieces.append(_format_block(motion[first:last], formats, ending, end))
    return b"".join(pieces)


def _format_block(values: np.ndarray, formats: list[str], ending: bytes,
                  last_ending: bytes) -> bytes:
    rows, columns = values.shape
    specs = [_fixed(fmt) for fmt in formats]
    python_column = np.array([spec is None for spec in specs])
    column_places = np.array([spec[0] if spec else 0 for spec in specs])
    trimmed = np.array([bool(spec and spec[1]) for spec in specs])
    keep = np.tile(np.where(trimmed, np.minimum(column_places, 1), column_places), rows)
    fallback_keep = np.tile(np.where(trimmed | python_column, 1,
                                     np.minimum(column_places, 6)), rows)
    flat = values.ravel()
    count = len(flat)
    places = np.tile(column_places, rows)
    python = np.tile(python_column, rows) | ~np.isfinite(flat)
    size = np.abs(np.where(python, 0.0, flat))
    negative = np.signbit(flat)
    power = np.tile(_POW10[column_places], rows)
    scaled = size * power
    digits = np.rint(scaled)
    exact = (digits / power == size) & (scaled < _EXACT_LIMIT)
    six = size * 1e6
    tie = np.abs(six - np.floor(six) - 0.5) < 1e-9 + six * 4.5e-16
    python |= ~exact & (tie | (six >= _EXACT_LIMIT))
    digits = np.where(python, 0.0, np.where(exact, digits, np.rint(six))).astype(np.int64)
    places = np.where(exact, places, 6)
    keep = np.where(exact, keep, fallback_keep)
    most = int(places.max())
    whole, fraction = np.divmod(digits, _POW10_INT[places])
    fraction *= _POW10_INT[most - places]  # every fraction at ``most`` decimals
    width = 1 + int(np.searchsorted(_POW10_INT[1:], whole.max(), side="right"))
    small = np.int32 if (whole.max() < 2**31 and most <= 9) else np.int64
    whole, fraction = whole.astype(small), fraction.astype(small)
    texts = {int(i): format_one(float(flat[i]), formats[int(i) % columns]).encode("ascii")
             for i in np.flatnonzero(python)}
    text_width = max([1 + width + 1 + most, *map(len, texts.values())])
    # one column of characters at a time (scalar divisors), rows in text order
    chars = np.zeros((count, text_width + len(ending)), np.uint8)
    shown = np.zeros(chars.shape, bool)
    chars[:, 0] = 45
    shown[:, 0] = negative
    for column in range(width):
        place = width - 1 - column
        chars[:, 1 + column] = (whole // small(_POW10_INT[place])) % 10 + 48
        shown[:, 1 + column] = whole >= _POW10_INT[place] if place else True
    dot = 1 + width
    for column in range(most):
        digit = (fraction // small(_POW10_INT[most - 1 - column])) % 10
        chars[:, dot + 1 + column] = digit + 48
    last = np.full(count, most, np.int8)  # decimals up to the last non-zero one
    for zeros in range(1, most + 1):
        last -= fraction % small(_POW10_INT[zeros]) == 0
    kept = np.maximum(last, keep)
    chars[:, dot] = 46
    shown[:, dot] = kept > 0
    for column in range(most):
        shown[:, dot + 1 + column] = kept > column
    for index, text in texts.items():
        chars[index, :len(text)] = np.frombuffer(text, np.uint8)
        shown[index, :text_width] = False
        shown[index, :len(text)] = True
    chars[:, text_width] = 32  # a space after each value, the line end after a row's last
    shown[:, text_width] = True
    chars[columns - 1::columns, text_width:] = np.frombuffer(ending, np.uint8)
    shown[columns - 1::columns, text_width:] = True
    if last_ending != ending:
        shown[-1, text_width + len(last_ending):] = False
    return np.compress(shown.ravel(), chars.ravel()).tobytes()
