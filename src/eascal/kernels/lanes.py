"""The plane fit's per-hit loops for four events at once, one per SIMD lane,
each lane with the arithmetic of a single event to the bit.

:func:`eascal.kernels.planefit.fit_event` sums its 12 moments hit by hit, in
order, with fused multiply-adds, and the same bits forbid reordering those
sums; one event's sums are then chains of dependent additions, about 4
cycles a hit on one core. Four events in the four lanes of one vector
register each keep their own order (lane j only ever adds lane j's terms),
so the vector loop gives every event exactly the bits of the scalar one, a
quarter of the instructions per hit. numba's vectoriser cannot be asked for
this (it does not prove the accumulators and the hits apart, and keeps the
scalar loop), so the two loops are written here in LLVM IR, each operation
as the scalar code has it: plain IEEE adds, subtractions, products and the
division by c, and ``llvm.fmuladd`` exactly where the general fit allows
contraction: like the general fit's contracted product and sum, it becomes
one fused multiply-add where the CPU has them and a product then a sum
where it has none, so that the two kernels agree on either.

The layout, per group of :data:`LANES` events: ``pos[i, c, j]`` the
coordinate c (x, y, z, τ = t − Δ̂; m and ns) of the i-th used hit of lane
j's event. A lane whose event has fewer hits than the group's longest is
padded with copies of its reference hit (its first used one): those rows
add terms +0 to its sums (a sum that starts at +0 is never −0, so adding
+0 leaves its bits), and their residuals are not summed.

Three hits of lane 0 at x = 0, 1, 2 m (the other lanes empty), then the
residual of a hit 1 ns late on a vertical plane front (t0 = 1 ns):

>>> import numpy as np
>>> from numba import njit
>>> @njit
... def moments(pos, k_max):
...     acc = np.empty((len(MOMENTS), LANES))
...     lane_moments(pos, pos[0].copy(), k_max, acc)
...     return acc
>>> pos = np.zeros((3, 4, LANES))
>>> pos[:, 0, 0] = [0.0, 1.0, 2.0]
>>> acc = moments(pos, 3)
>>> acc[MOMENTS.index("dx")].tolist(), acc[MOMENTS.index("dx dx")].tolist()
([3.0, 0.0, 0.0, 0.0], [5.0, 0.0, 0.0, 0.0])
>>> @njit
... def residuals(pos, fit, k_max):
...     res = np.empty((pos.shape[0], 2, LANES))
...     lane_residuals(pos, fit, k_max, res)
...     return res
>>> fit = np.zeros((4, LANES))
>>> fit[0], fit[3] = 1.0, 1.0                     # t0 = 1 ns, n = 1 (vertical)
>>> hit = np.zeros((1, 4, LANES))
>>> hit[0, 3, 0] = 2.0                            # lane 0: τ = 2 ns at the origin
>>> residuals(hit, fit, 1)[0, :, 0].tolist()      # r, r²
[1.0, 1.0]
"""

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from .constants import C_M_PER_NS

#: Events fitted at once: the float64 lanes of an AVX2 register.
LANES = 4
#: The moment sums of :func:`lane_moments`, in this order (dt = c (τ − τ_r)).
MOMENTS = ("dx", "dy", "dz", "dt", "dx dx", "dx dy", "dy dy", "dx dz", "dy dz", "dx dt",
           "dy dt")

_F64 = ir.DoubleType()
_VEC = ir.VectorType(_F64, LANES)
_I64 = ir.IntType(64)
#: c in m/ns in every lane.
_C_LIGHT = ir.Constant(_VEC, [C_M_PER_NS] * LANES)


def _int(value: int) -> ir.Constant:
    return ir.Constant(_I64, value)


def _check(*arrays):
    """The arrays' numba types are C-contiguous float64 (the IR below reads
    them as packed rows of LANES doubles)."""
    for a in arrays:
        if not (isinstance(a, types.Array) and a.dtype == types.float64 and a.layout == "C"):
            raise TypeError(f"expected a C-contiguous float64 array, got {a}")


def _rows(context, builder, signature, args, *positions):
    """The data pointers, as <LANES x double>*, of the array arguments at
    ``positions`` of an intrinsic's call."""
    return [builder.bitcast(context.make_array(signature.args[k])(context, builder, args[k]).data,
                            _VEC.as_pointer()) for k in positions]


def _load(builder, rows, index):
    return builder.load(builder.gep(rows, [index]), align=8)


def _store(builder, value, rows, index):
    builder.store(value, builder.gep(rows, [index]), align=8)


def _for_rows(builder, n, body):
    """for i in range(n): body(i), n an int64 value."""
    entry = builder.block
    head = builder.append_basic_block("rows.head")
    loop = builder.append_basic_block("rows.body")
    done = builder.append_basic_block("rows.done")
    builder.branch(head)
    builder.position_at_end(head)
    i = builder.phi(_I64)
    i.add_incoming(_int(0), entry)
    builder.cbranch(builder.icmp_signed("<", i, n), loop, done)
    builder.position_at_end(loop)
    body(i)
    i.add_incoming(builder.add(i, _int(1)), builder.block)
    builder.branch(head)
    builder.position_at_end(done)


# Each moment as the indices of its factors (0 … 3: dx, dy, dz, dt): one, a
# sum; two, a product fused into the sum.
_TERMS = tuple(tuple(("dx", "dy", "dz", "dt").index(f) for f in name.split())
               for name in MOMENTS)
# The moments of each loop of lane_moments (indices into MOMENTS): those of
# the positions alone, then those with the times.
_MOMENT_LOOPS = (tuple(i for i, t in enumerate(_TERMS) if 3 not in t),
                 tuple(i for i, t in enumerate(_TERMS) if 3 in t))


def _moment_loop(builder, fma, pos_rows, r, k_max, group):
    """Emit one loop over the rows 0 … ``k_max`` − 1 that sums the moments
    ``group`` (indices into MOMENTS) about the reference vectors ``r``;
    returns their sums (vectors)."""
    needed = sorted({a for m in group for a in _TERMS[m]})
    # Accumulators in the entry block's allocas: LLVM keeps them in registers
    # (no memory aliases them).
    cells = [cgutils.alloca_once(builder, _VEC) for _ in group]
    for cell in cells:
        builder.store(ir.Constant(_VEC, [0.0] * LANES), cell)

    def body(i):
        base = builder.mul(i, _int(4))
        delta = {}
        for a in needed:
            v = builder.fsub(_load(builder, pos_rows, builder.add(base, _int(a))), r[a])
            delta[a] = builder.fmul(_C_LIGHT, v) if a == 3 else v
        for cell, m in zip(cells, group):
            old = builder.load(cell)
            term = _TERMS[m]
            if len(term) == 2:
                new = builder.call(fma, [delta[term[0]], delta[term[1]], old])
            else:
                new = builder.fadd(old, delta[term[0]])
            builder.store(new, cell)

    _for_rows(builder, k_max, body)
    return [builder.load(cell) for cell in cells]


@intrinsic
def lane_moments(typingctx, pos, ref, k_max, acc):
    """Fill ``acc`` (len(MOMENTS) × LANES) with each lane's moment sums over
    rows 0 … ``k_max`` − 1 of ``pos`` about ``ref`` (4 × LANES: x, y, z, τ
    of each lane's reference hit): per lane, Σ dx, …, Σ dy dt in the order
    of :data:`MOMENTS`, the hits added in order, the products fused into
    the sums as by :func:`eascal.kernels.planefit.fit_event`."""
    _check(pos, ref, acc)
    sig = types.void(pos, ref, types.int64, acc)

    def codegen(context, builder, signature, args):
        pos_rows, ref_rows, acc_rows = _rows(context, builder, signature, args, 0, 1, 3)
        fma = cgutils.get_or_insert_function(builder.module, ir.FunctionType(_VEC, [_VEC] * 3),
                                             f"llvm.fmuladd.v{LANES}f64")
        r = [_load(builder, ref_rows, _int(c)) for c in range(4)]
        # Two loops over the rows, each with its accumulators and operands in
        # the 16 vector registers: all 11 in one loop spilled to the stack,
        # store-to-load latency on their chains (3.3 cycles a hit measured,
        # 1.5 as two loops).
        for group in _MOMENT_LOOPS:
            sums = _moment_loop(builder, fma, pos_rows, r, args[2], group)
            for c, s in zip(group, sums):
                _store(builder, s, acc_rows, _int(c))
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def lane_residuals(typingctx, pos, fit, k_max, res):
    """Rows 0 … ``k_max`` − 1 of ``res`` (rows × 2 × LANES): each hit's
    residual r and r², ns, with lane j's plane ``fit[:, j]`` (t0, l, m, n),
    as :func:`eascal.kernels.planefit.residual` of τ (strict IEEE)."""
    _check(pos, fit, res)
    sig = types.void(pos, fit, types.int64, res)

    def codegen(context, builder, signature, args):
        pos_rows, fit_rows, res_rows = _rows(context, builder, signature, args, 0, 1, 3)
        t0, l, m, n = (_load(builder, fit_rows, _int(c)) for c in range(4))

        def body(i):
            base = builder.mul(i, _int(4))
            x, y, z, t = (_load(builder, pos_rows, builder.add(base, _int(c)))
                          for c in range(4))
            # t − t0 + (l x + m y + n z)/c, left to right as residual() has it.
            along = builder.fadd(builder.fadd(builder.fmul(l, x), builder.fmul(m, y)),
                                 builder.fmul(n, z))
            r = builder.fadd(builder.fsub(t, t0), builder.fdiv(along, _C_LIGHT))
            out = builder.mul(i, _int(2))
            _store(builder, r, res_rows, out)
            _store(builder, builder.fmul(r, r), res_rows, builder.add(out, _int(1)))

        _for_rows(builder, args[2], body)
        return context.get_dummy_value()

    return sig, codegen
