"""SUSAN's corner test on 64 pixels at a time: the USAN sums in LLVM vector code.

The reference program (and :func:`dac_ros.kernels.susan_kernels.corner_responses`) computes
each pixel's USAN area ``n = 100 + sum_k c(|I(p + o_k) - I(p)|)`` over the 36 ring offsets
``o_k`` with a look-up table, one pixel at a time. A table look-up does not vectorise;
comparisons do. The similarity ``c(k) = trunc(100 exp(-(k / t)^6))`` is non-increasing in k,
so with its *steps*
``k_1 < ... < k_m`` (the k where ``c(k) > c(k + 1)``) and *drops* ``w_j = c(k_j) - c(k_j + 1)``

    c(k) = sum_j w_j [k <= k_j]                                            (exact integers)

since the sum telescopes to ``c(k) - c(256) = c(k)``. m grows with t (5 steps at t = 4.4,
18 at t = 20, 33 at t = 40), and each step costs a compare, a select and an add per offset.
Where the CPU has a byte shuffle (x86's ``pshufb``: SSSE3, AVX2 or AVX-512BW) and the table
is zero beyond k = 30 (t up to about 24), the kernel looks c up instead, at a cost that does
not grow with t: ``c(k) = T[min(k, 15)]`` with the table's first 16 entries (when c(15) = 0),
or ``T_lo[k] | T_hi[k - 16]`` with its first 32, a shuffle returning 0 for an index with its
top bit set (:data:`TABLE_ENTRIES`). Without a shuffle the steps are used while m <=
:data:`MAX_STEPS`, the scalar kernel beyond.

For 64 neighbouring pixels of a row (one ``<64 x i8>`` vector) the kernel sums n and the
centroid moments ``x = sum_k c_k dx_k``, ``y = sum_k c_k dy_k`` over the 36 offsets, in
registers, and stores ``R = g - n`` where ``n < g`` (and, for the full corner test,
``x^2 + y^2 > n^2 / 2``, integer division), else 0, with x and y, and a bit mask of the
lanes that passed. The reference's last test (the three pixels towards the centroid) is then
done, scalar, on those few pixels only (``dac_ros.kernels.susan_kernels.corner_points``). The
results equal the scalar kernel's bit for bit (``test/test_susan.py`` compares them on real images,
thresholds and shapes; ``test/test_fuzz_core.py`` on random ones).

numba has no vector types, so the body is LLVM IR built with llvmlite inside a numba
intrinsic. Apart from the shuffle, it uses only target-independent IR (``<64 x i8>`` loads,
compares, selects, adds), which LLVM lowers to whatever the CPU has (AVX-512, AVX2 or SSE2
registers); the shuffle is the x86 intrinsic of the widest byte shuffle the compile target
has (:data:`BYTE_SHUFFLE`, read from numba's target features). Its loads are
unchecked pointer reads: :func:`corner_rows` checks the band against the image before calling
it, and the ring reaches 3 px, so every read stays inside the image.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import config, njit, types
from numba.core import cgutils
from numba.core.codegen import get_host_cpu_features
from numba.core.extending import intrinsic

__all__ = [
    "BYTE_SHUFFLE",
    "LANES",
    "MAX_STEPS",
    "REACH",
    "TABLE_ENTRIES",
    "chunk_count",
    "chunk_starts",
    "corner_rows",
    "lowest_set_bit",
    "similarity_steps",
    "similarity_table",
]

#: Pixels per vector.
LANES = 64
#: Most similarity steps for which the vector kernel sums them (``corner_response``'s "auto",
#: where it cannot look c up): up to t = 20, the reference's. Measured on 640 x 480
#: pictures, raw and smoothed, vector / scalar time: 0.2-0.5 at 9 steps (t = 8), 0.3-0.85
#: at 18 (t = 20; 1.5 on a smooth, flat one), 0.4-1.9 at 22 (t = 25).
MAX_STEPS = 18
#: How far the 37-pixel mask reaches from its nucleus, px.
REACH = 3
#: Table sizes of the looked-up similarity: 16 entries (one shuffle) or 32 (two).
TABLE_ENTRIES = (16, 32)


def _byte_shuffle(features: str) -> tuple[str, int] | None:
    """The widest x86 byte shuffle in an LLVM feature string ("+avx2,-avx512bw,..."): its
    intrinsic's name and width in bytes, or None.
    """
    enabled = {f[1:] for f in features.split(",") if f.startswith("+")}
    for feature, name, width in (
        ("avx512bw", "llvm.x86.avx512.pshuf.b.512", 64),
        ("avx2", "llvm.x86.avx2.pshuf.b", 32),
        ("ssse3", "llvm.x86.ssse3.pshuf.b.128", 16),
    ):
        if feature in enabled:
            return name, width
    return None


#: The byte shuffle the kernel's similarity look-up uses (intrinsic, bytes per call), from the
#: features numba compiles for (``NUMBA_CPU_FEATURES``, else the host's); None: no look-up,
#: the steps are summed.
BYTE_SHUFFLE = _byte_shuffle(
    config.CPU_FEATURES if config.CPU_FEATURES is not None else get_host_cpu_features()
)

#: The 36 ring offsets (dx, dy) of the mask, nucleus excluded: the same as susan_kernels.RING,
#: repeated here because the IR is generated from them at import (one unrolled step each).
_RING = tuple(
    (dx, dy)
    for dy in range(-3, 4)
    for dx in range(-3, 4)
    if dx * dx + dy * dy <= 11 and (dx, dy) != (0, 0)
)

_I8, _I16, _I32, _I64 = ir.IntType(8), ir.IntType(16), ir.IntType(32), ir.IntType(64)
_V8, _V16, _V32 = (ir.VectorType(t, LANES) for t in (_I8, _I16, _I32))


def similarity_steps(lut: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Steps ``k_j`` and drops ``w_j`` of a similarity table (see the module docstring).

    Parameters
    ----------
    lut : (256,) uint8, non-increasing (:func:`dac_ros.susan.brightness_lut`).

    Returns
    -------
    steps, drops : (m,) uint8 each, ``sum_j drops[j] * (k <= steps[j]) == lut[k]`` for every k.
    """
    table = np.asarray(lut, np.int64)
    if table.shape != (256,) or np.any(np.diff(table) > 0) or table.min() < 0 or table.max() > 255:
        raise ValueError("lut must be 256 non-increasing values in 0..255")
    following = np.append(table[1:], 0)
    steps = np.flatnonzero(table > following)
    return steps.astype(np.uint8), (table[steps] - following[steps]).astype(np.uint8)


def similarity_table(steps: np.ndarray, drops: np.ndarray) -> np.ndarray | None:
    """The brightness table rebuilt from its steps, as the look-up reads it: (64,) uint8 (16
    entries repeated in each 16-byte lane of a shuffle) if c(15) = 0, (128,) (entries 0-15,
    then 16-31) if c(31) = 0, else None (the table is too wide to look up).
    """
    last = int(steps.max()) if len(steps) else -1
    k = np.arange(32)
    table = (drops[None, :].astype(np.int64) * (k[:, None] <= steps[None, :])).sum(axis=1)
    if last < 15:
        return np.tile(table[:16], 4).astype(np.uint8)
    if last < 31:
        return np.concatenate([np.tile(table[:16], 4), np.tile(table[16:], 4)]).astype(np.uint8)
    return None


def _shuffle_bytes(builder, table, index):
    """<64 x i8>: ``table[index & 15]`` in each lane, 0 where the index has its top bit set
    (pshufb's rule). ``table`` holds the same 16 entries in each 16-byte lane.
    """
    name, width = BYTE_SHUFFLE
    part_type = ir.VectorType(_I8, width)
    shuffle = cgutils.get_or_insert_function(
        builder.module, ir.FunctionType(part_type, [part_type, part_type]), name
    )
    parts = []
    for start in range(0, LANES, width):
        lanes = ir.Constant(ir.VectorType(_I32, width), list(range(start, start + width)))
        parts.append(
            builder.call(
                shuffle,
                [
                    builder.shuffle_vector(table, table, lanes),
                    builder.shuffle_vector(index, index, lanes),
                ],
            )
        )
    while len(parts) > 1:  # concatenate pairwise
        size = 2 * parts[0].type.count
        joined = ir.Constant(ir.VectorType(_I32, size), list(range(size)))
        parts = [
            builder.shuffle_vector(parts[i], parts[i + 1], joined) for i in range(0, len(parts), 2)
        ]
    return parts[0]


def _splat(vector_type, value):
    return ir.Constant(vector_type, [ir.Constant(vector_type.element, value)] * LANES)


def _broadcast(builder, value, vector_type):
    lane0 = builder.insert_element(
        ir.Constant(vector_type, ir.Undefined), value, ir.Constant(_I32, 0)
    )
    return builder.shuffle_vector(
        lane0,
        ir.Constant(vector_type, ir.Undefined),
        ir.Constant(ir.VectorType(_I32, LANES), [0] * LANES),
    )


@intrinsic(prefer_literal=True)
def _corner_rows_ir(
    typingctx,
    image,
    steps,
    drops,
    table,
    entries,
    g,
    full,
    response,
    moment_x,
    moment_y,
    masks,
    band,
):
    """void(image (H, W) u1 C, steps (m,) u1, drops (m,) u1, table (64 or 128,) u1,
    entries literal int, g int, full literal bool, response (H, W) i4 C, moment_x,
    moment_y (H, W) i2 C, masks (H, chunks) u8 C, band (y0, y1, x0, x1) UniTuple int64).
    ``entries``: 0 sums the steps, 16 or 32 looks c up in ``table``
    (:func:`similarity_table`). Unchecked: :func:`corner_rows` is the only caller.
    """
    if not isinstance(full, types.BooleanLiteral) or not isinstance(entries, types.IntegerLiteral):
        return None
    table_entries = entries.literal_value
    if table_entries not in (0, *TABLE_ENTRIES) or (table_entries and BYTE_SHUFFLE is None):
        return None
    arrays_ok = (
        image.ndim == 2
        and image.dtype == types.uint8
        and image.layout == "C"
        and response.ndim == 2
        and response.dtype == types.int32
        and response.layout == "C"
        and all(
            m.ndim == 2 and m.dtype == types.int16 and m.layout == "C" for m in (moment_x, moment_y)
        )
        and masks.ndim == 2
        and masks.dtype == types.uint64
        and masks.layout == "C"
        and steps.ndim == 1
        and drops.ndim == 1
        and steps.dtype == types.uint8
        and drops.dtype == types.uint8
        and table.ndim == 1
        and table.dtype == types.uint8
    )
    if not arrays_ok:
        return None
    centroid_test = full.literal_value
    signature = types.void(
        image, steps, drops, table, entries, g, full, response, moment_x, moment_y, masks, band
    )

    def codegen(context, builder, sig, args):
        image_a = context.make_array(sig.args[0])(context, builder, args[0])
        steps_a = context.make_array(sig.args[1])(context, builder, args[1])
        drops_a = context.make_array(sig.args[2])(context, builder, args[2])
        table_a = context.make_array(sig.args[3])(context, builder, args[3])
        outputs = [context.make_array(sig.args[i])(context, builder, args[i]) for i in (7, 8, 9)]
        g_value = context.cast(builder, args[5], sig.args[5], types.int32)
        masks_a = context.make_array(sig.args[10])(context, builder, args[10])
        y0, y1, x0, x1 = cgutils.unpack_tuple(builder, args[11], 4)
        mask_row_length = builder.extract_value(masks_a.shape, 1)
        width = builder.extract_value(image_a.shape, 1)
        step_count = builder.extract_value(steps_a.shape, 0)
        lanes = ir.Constant(_I64, LANES)
        g_vector = _broadcast(builder, g_value, _V32)
        similarity = cgutils.alloca_once(builder, _V8)

        def vector_at(pointer, index, vector_type):
            return builder.bitcast(builder.gep(pointer, [index]), vector_type.as_pointer())

        tables = [
            builder.load(vector_at(table_a.data, ir.Constant(_I64, start), _V8), align=1)
            for start in range(0, table_entries * 4, LANES)
        ]

        def looked_up(difference):
            """c(difference) from the table: one shuffle of min(k, 15), or two for 32."""
            if table_entries == 16:
                below = builder.icmp_unsigned("<", difference, _splat(_V8, 15))
                return _shuffle_bytes(
                    builder, tables[0], builder.select(below, difference, _splat(_V8, 15))
                )
            below = builder.icmp_unsigned("<", difference, _splat(_V8, 31))
            index = builder.select(below, difference, _splat(_V8, 31))
            low = builder.select(
                builder.icmp_unsigned("<", index, _splat(_V8, 16)), index, _splat(_V8, 0x80)
            )
            high = builder.sub(index, _splat(_V8, 16))  # below 16: wraps to >= 0xF0, gives 0
            return builder.or_(
                _shuffle_bytes(builder, tables[0], low), _shuffle_bytes(builder, tables[1], high)
            )

        chunks = builder.udiv(builder.add(builder.sub(x1, x0), ir.Constant(_I64, LANES - 1)), lanes)
        last_start = builder.sub(x1, lanes)
        with cgutils.for_range(builder, builder.sub(y1, y0)) as row_loop:
            row = builder.add(row_loop.index, y0)
            with cgutils.for_range(builder, chunks) as chunk_loop:
                start = builder.add(x0, builder.mul(chunk_loop.index, lanes))
                # The last chunk ends at x1: it overlaps the one before and rewrites the
                # same values there.
                start = builder.select(
                    builder.icmp_signed(">", start, last_start), last_start, start
                )
                centre = builder.add(builder.mul(row, width), start)
                nucleus = builder.load(vector_at(image_a.data, centre, _V8), align=1)
                area = _splat(_V16, 100)
                x_moment = _splat(_V16, 0)
                y_moment = _splat(_V16, 0)
                for dx, dy in _RING:
                    offset = builder.add(
                        builder.mul(ir.Constant(_I64, dy), width), ir.Constant(_I64, dx)
                    )
                    pixel = builder.load(
                        vector_at(image_a.data, builder.add(centre, offset), _V8), align=1
                    )
                    brighter = builder.icmp_unsigned(">", pixel, nucleus)
                    difference = builder.sub(
                        builder.select(brighter, pixel, nucleus),
                        builder.select(brighter, nucleus, pixel),
                    )
                    if table_entries:
                        c = builder.zext(looked_up(difference), _V16)
                    else:
                        builder.store(_splat(_V8, 0), similarity)
                        with cgutils.for_range(builder, step_count) as step_loop:
                            k = builder.load(builder.gep(steps_a.data, [step_loop.index]))
                            w = builder.load(builder.gep(drops_a.data, [step_loop.index]))
                            within = builder.icmp_unsigned(
                                "<=", difference, _broadcast(builder, k, _V8)
                            )
                            gain = builder.select(
                                within, _broadcast(builder, w, _V8), _splat(_V8, 0)
                            )
                            builder.store(builder.add(builder.load(similarity), gain), similarity)
                        c = builder.zext(builder.load(similarity), _V16)
                    area = builder.add(area, c)
                    if dx:
                        x_moment = builder.add(x_moment, builder.mul(c, _splat(_V16, dx)))
                    if dy:
                        y_moment = builder.add(y_moment, builder.mul(c, _splat(_V16, dy)))
                n = builder.zext(area, _V32)
                corner = builder.icmp_signed("<", n, g_vector)
                if centroid_test:
                    x32, y32 = builder.sext(x_moment, _V32), builder.sext(y_moment, _V32)
                    spread = builder.add(builder.mul(x32, x32), builder.mul(y32, y32))
                    half_n2 = builder.lshr(builder.mul(n, n), _splat(_V32, 1))
                    corner = builder.and_(corner, builder.icmp_signed(">", spread, half_n2))
                value = builder.select(corner, builder.sub(g_vector, n), _splat(_V32, 0))
                mask_index = builder.add(builder.mul(row, mask_row_length), chunk_loop.index)
                builder.store(
                    builder.bitcast(corner, _I64), builder.gep(masks_a.data, [mask_index])
                )
                for output, vector, vector_type, align in (
                    (outputs[0], value, _V32, 4),
                    (outputs[1], x_moment, _V16, 2),
                    (outputs[2], y_moment, _V16, 2),
                ):
                    builder.store(vector, vector_at(output.data, centre, vector_type), align=align)
        return context.get_dummy_value()

    return signature, codegen


@njit(cache=True, nogil=True)
def _corner_rows_full(image, steps, drops, table, g, response, moment_x, moment_y, masks, band):
    _corner_rows_ir(
        image, steps, drops, table, 0, g, True, response, moment_x, moment_y, masks, band
    )


@njit(cache=True, nogil=True)
def _corner_rows_quick(image, steps, drops, table, g, response, moment_x, moment_y, masks, band):
    _corner_rows_ir(
        image, steps, drops, table, 0, g, False, response, moment_x, moment_y, masks, band
    )


if BYTE_SHUFFLE is not None:

    @njit(cache=True, nogil=True)
    def _corner_rows_full_table(
        image, steps, drops, table, g, response, moment_x, moment_y, masks, band
    ):
        if table.shape[0] == 64:
            _corner_rows_ir(
                image, steps, drops, table, 16, g, True, response, moment_x, moment_y, masks, band
            )
        else:
            _corner_rows_ir(
                image, steps, drops, table, 32, g, True, response, moment_x, moment_y, masks, band
            )

    @njit(cache=True, nogil=True)
    def _corner_rows_quick_table(
        image, steps, drops, table, g, response, moment_x, moment_y, masks, band
    ):
        if table.shape[0] == 64:
            _corner_rows_ir(
                image, steps, drops, table, 16, g, False, response, moment_x, moment_y, masks, band
            )
        else:
            _corner_rows_ir(
                image, steps, drops, table, 32, g, False, response, moment_x, moment_y, masks, band
            )


def _corner_rows_numpy(image, steps, drops, g, full, response, moment_x, moment_y, masks, band):
    """The vector kernel's arithmetic in NumPy, for runs without the JIT
    (``NUMBA_DISABLE_JIT=1``, where an intrinsic cannot run): the same sums of steps, and
    fancy indexing, which raises on a read outside the image.
    """
    y0, y1, x0, x1 = band
    rows, cols = np.mgrid[y0:y1, x0:x1]
    nucleus = image[rows, cols].astype(np.int32)
    area = np.full(nucleus.shape, 100, np.int32)
    x_moment = np.zeros_like(area)
    y_moment = np.zeros_like(area)
    for dx, dy in _RING:
        difference = np.abs(image[rows + dy, cols + dx].astype(np.int32) - nucleus)
        c = sum(int(w) * (difference <= int(k)) for k, w in zip(steps, drops, strict=True))
        area += c
        x_moment += c * dx
        y_moment += c * dy
    corner = area < g
    if full:
        corner &= x_moment**2 + y_moment**2 > area**2 // 2
    response[rows, cols] = np.where(corner, g - area, 0)
    moment_x[rows, cols] = x_moment
    moment_y[rows, cols] = y_moment
    for index, start in enumerate(chunk_starts(x0, x1)):
        lanes = corner[:, start - x0 : start - x0 + LANES]
        masks[y0:y1, index] = (lanes.astype(np.uint64) << np.arange(LANES, dtype=np.uint64)).sum(
            axis=1, dtype=np.uint64
        )


def chunk_starts(x0: int, x1: int) -> range | list[int]:
    """First columns of the vectors covering ``x0 .. x1 - 1`` (``x1 - x0 >= LANES``): every
    LANES px, the last moved back to end at x1 (so it overlaps the one before).
    """
    starts = list(range(x0, x1, LANES))
    starts[-1] = x1 - LANES
    return starts


def chunk_count(x0: int, x1: int) -> int:
    """``len(chunk_starts(x0, x1))``."""
    return -(-(x1 - x0) // LANES)


if config.DISABLE_JIT:

    def lowest_set_bit(bits) -> int:
        """Index of the lowest set bit of a non-zero uint64."""
        bits = int(bits)
        return (bits & -bits).bit_length() - 1
else:

    @intrinsic
    def lowest_set_bit(typingctx, bits):
        """Index of the lowest set bit of a non-zero uint64 (LLVM's cttz)."""
        if bits != types.uint64:
            return None

        def codegen(context, builder, sig, args):
            cttz = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(_I64, [_I64, ir.IntType(1)]), "llvm.cttz.i64"
            )
            return builder.call(cttz, [args[0], ir.Constant(ir.IntType(1), 1)])

        return types.int64(types.uint64), codegen


#: The table argument of the kernels that sum the steps (they do not read it).
_NO_TABLE = np.zeros(LANES, np.uint8)


def corner_rows(
    image: np.ndarray,
    steps: np.ndarray,
    drops: np.ndarray,
    g: int,
    full: bool,
    response: np.ndarray,
    moment_x: np.ndarray,
    moment_y: np.ndarray,
    masks: np.ndarray,
    rows: tuple[int, int],
    columns: tuple[int, int],
    similarity: str | np.ndarray = "auto",
) -> None:
    """Fill ``response``, ``moment_x``, ``moment_y`` and ``masks`` in the band ``rows`` x
    ``columns``.

    Parameters
    ----------
    image : (H, W) uint8, C-contiguous
    steps, drops : (m,) uint8
        :func:`similarity_steps` of the brightness table.
    g : int
        Geometric threshold, reference units (n counts 100 per pixel).
    full : bool
        Also require ``x^2 + y^2 > n^2 // 2`` (the full corner test's centroid distance).
    response : (H, W) int32, C-contiguous
        Receives ``g - n`` where the tests pass, else 0.
    moment_x, moment_y : (H, W) int16, C-contiguous
        Receive ``sum_k c_k dx_k`` and ``sum_k c_k dy_k``.
    masks : (H, >= chunk_count(*columns)) uint64, C-contiguous
        ``masks[y, i]`` bit l is set where the tests pass at column ``chunk_starts(*columns)[i]
        + l``: the nonzero response pixels, found without reading the map again.
    rows, columns : (start, stop)
        The band; it must lie :data:`REACH` px inside the image and span at least
        :data:`LANES` columns.
    similarity : {"auto", "table", "steps"} or ndarray
        How c(k) is computed, every choice giving the same results: "table" looks it up
        (needs :data:`BYTE_SHUFFLE` and c(31) = 0), "steps" sums the steps, "auto" looks up
        where it can; or :func:`similarity_table`'s array for these steps, to look up without
        building the table again (a caller filling band after band).
    """
    h, w = image.shape
    (y0, y1), (x0, x1) = rows, columns
    if not (image.dtype == np.uint8 and image.flags.c_contiguous):
        raise ValueError("image must be a C-contiguous uint8 array")
    for name, array, dtype in (
        ("response", response, np.int32),
        ("moment_x", moment_x, np.int16),
        ("moment_y", moment_y, np.int16),
    ):
        if array.shape != image.shape or array.dtype != dtype or not array.flags.c_contiguous:
            raise ValueError(
                f"{name} must be a C-contiguous {np.dtype(dtype)} array of the "
                f"image's shape {image.shape}, got {array.dtype} {array.shape}"
            )
    if (
        masks.dtype != np.uint64
        or masks.ndim != 2
        or masks.shape[0] != h
        or masks.shape[1] < chunk_count(x0, x1)
        or not masks.flags.c_contiguous
    ):
        raise ValueError(
            f"masks must be a C-contiguous uint64 array of {h} rows and at least "
            f"{chunk_count(x0, x1)} columns, got {masks.dtype} {masks.shape}"
        )
    if steps.shape != drops.shape or steps.ndim != 1:
        raise ValueError("steps and drops must be 1-D arrays of one length")
    if not (REACH <= y0 <= y1 <= h - REACH and x0 >= REACH and x0 + LANES <= x1 <= w - REACH):
        raise ValueError(
            f"band rows {rows} x columns {columns} must lie {REACH} px inside the "
            f"{w} x {h} image and span at least {LANES} columns"
        )
    steps, drops = np.ascontiguousarray(steps, np.uint8), np.ascontiguousarray(drops, np.uint8)
    if isinstance(similarity, np.ndarray):
        table = similarity
        if table.dtype != np.uint8 or table.shape not in ((64,), (128,)):
            raise ValueError(
                f"a similarity table is (64,) or (128,) uint8, got {table.dtype} {table.shape}"
            )
        similarity = "table"
    elif similarity in ("auto", "table"):
        table = similarity_table(steps, drops)
    elif similarity == "steps":
        table = None
    else:
        raise ValueError(f"similarity must be 'auto', 'table' or 'steps', got {similarity!r}")
    if similarity == "table" and (table is None or BYTE_SHUFFLE is None):
        raise ValueError(
            "the similarity look-up needs an x86 byte shuffle (SSSE3) and c(31) = 0; "
            f"byte shuffle: {BYTE_SHUFFLE}, last step: {int(steps.max()) if len(steps) else None}"
        )
    band = (int(y0), int(y1), int(x0), int(x1))
    if config.DISABLE_JIT:
        _corner_rows_numpy(
            image, steps, drops, int(g), full, response, moment_x, moment_y, masks, band
        )
        return
    if table is not None and BYTE_SHUFFLE is not None:
        kernel = _corner_rows_full_table if full else _corner_rows_quick_table
    else:
        kernel, table = (_corner_rows_full if full else _corner_rows_quick), _NO_TABLE
    kernel(image, steps, drops, table, int(g), response, moment_x, moment_y, masks, band)
