"""The one native calling convention of every control law.

A law's kernel is one numba function compiled eagerly for :data:`LAW_SIGNATURE`
(use the :func:`law_kernel` decorator). Every law has the same signature, so
the simulator's compiled stage is compiled (and cached on disk) once, and calls
whichever law a run uses through a function pointer:

* from Python, the stage receives the kernel's address (:func:`law_address`) as
  an integer in its parameter array, and turns it back into a callable with
  :func:`law_at`. Passing the kernel object itself as an argument would cost
  about 50 µs per call from Python (numba resolves the object's address on every
  call), which is more than a whole integration step;
* from compiled code (a block that loops over steps, stages and followers),
  :data:`LawFunction` is the numba type of a kernel value, e.g. in an explicit
  ``njit`` signature. One call through the pointer costs about 20 ns.

:func:`vector` and :func:`matrix` make the contiguous views a law is called
with. Unlike ``a[i:j].reshape(...)`` (about 30 ns in numba) they cost nothing
and touch no reference count; they do no bounds checks, so only code that has
checked its layout (``toolkit.control.laws.layout``) uses them.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.core.dispatcher import Dispatcher
from numba.experimental.function_type import _get_jit_address
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array

from toolkit.errors import ControllerError

F8 = types.float64
VECTOR = types.Array(F8, 1, "C")
"""numba type of a C-contiguous float64 vector."""
MATRIX = types.Array(F8, 2, "C")
"""numba type of a C-contiguous float64 matrix."""

LAW_SIGNATURE = types.void(
    F8,  # t [s]
    VECTOR,  # q (p,) [rad]
    VECTOR,  # qd (p,) [rad/s]
    MATRIX,  # ref (4, p): q_r, q_r', q_r'', q_r'''
    MATRIX,  # env (6, p): ka, kb, ka', kb', ka'', kb''
    MATRIX,  # gains (n_gains, p)
    MATRIX,  # consts: the law's constant block
    VECTOR,  # state: the follower's adaptive state
    MATRIX,  # nominal (p + 1, p): M_n rows then h_n; (0, p) for model-free laws
    VECTOR,  # tau (p,) out [N·m]
    VECTOR,  # dstate out, like state
    MATRIX,  # diag (n_diag, p) out: Z1, Z2, r, then the law's own signals
    VECTOR,  # work: scratch
)
"""Signature of every law kernel: ``(t, q, qd, ref, env, gains, consts, state,
nominal, tau, dstate, diag, work) -> None``. See :class:`toolkit.control.laws.Law`."""

LawFunction = types.FunctionType(LAW_SIGNATURE)
"""numba type of a law kernel passed as a first-class function value."""

TEAM_SIGNATURE = types.int64(F8, types.int64, VECTOR, types.Array(types.int64, 1, "C"), VECTOR)
"""Signature of a law's team evaluator: ``(t, slot, work, iparams, inputs) -> code``, every
follower's law at one stage (see ``toolkit.control.laws.team``)."""

TeamFunction = types.FunctionType(TEAM_SIGNATURE)
"""numba type of a team evaluator passed as a first-class function value."""


def law_kernel(fn: Callable) -> Dispatcher:
    """Compile ``fn`` as a law kernel: ``njit(LAW_SIGNATURE, cache=True)``.

    The machine code is cached in numba's cache folder, ``$XDG_CACHE_HOME/elteam/numba``
    unless ``NUMBA_CACHE_DIR`` says otherwise (:func:`toolkit.files.use_private_numba_cache`),
    so a law compiles once; a plug-in's
    kernels cache in the private plug-in folder instead (see
    :mod:`~toolkit.control.laws.registry`). If no
    cache folder can be written at all, the kernel is compiled without a cache
    and a warning says how to give it one (``NUMBA_CACHE_DIR``).
    """
    try:
        return njit(LAW_SIGNATURE, cache=True)(fn)
    except RuntimeError as exc:
        if "cannot cache" not in str(exc):
            raise
        warnings.warn(
            f"law kernel {fn.__qualname__}: numba cannot cache it ({exc}); it is compiled "
            "anew in every process. Set NUMBA_CACHE_DIR to a writable folder to cache it.",
            RuntimeWarning,
            stacklevel=2,
        )
        return njit(LAW_SIGNATURE)(fn)


def is_law_kernel(obj: object) -> bool:
    """True when ``obj`` is a numba function compiled for :data:`LAW_SIGNATURE`."""
    return isinstance(obj, Dispatcher) and LAW_SIGNATURE.args in obj.overloads


def team_address(team: Dispatcher) -> int:
    """Address of a team evaluator's compiled code, for :func:`team_at`."""
    return int(_get_jit_address(team, TEAM_SIGNATURE))


def law_address(kernel: Dispatcher) -> int:
    """Address of ``kernel``'s compiled code, for :func:`law_at`.

    The address is valid while ``kernel`` is alive: keep a reference to it.

    Raises:
        ControllerError: if ``kernel`` is not compiled for :data:`LAW_SIGNATURE`.
    """
    if not is_law_kernel(kernel):
        raise ControllerError(
            f"{kernel!r} is not a law kernel: decorate it with @law_kernel "
            "(numba njit(LAW_SIGNATURE, cache=True))"
        )
    return int(_get_jit_address(kernel, LAW_SIGNATURE))


def _function_codegen(ftype):
    def codegen(context, builder, sig, args):
        fn = cgutils.create_struct_proxy(ftype)(context, builder)
        voidptr = context.get_value_type(types.voidptr)
        fn.jit_addr = builder.inttoptr(args[0], voidptr)
        fn.c_addr = ir.Constant(voidptr, None)
        fn.py_addr = ir.Constant(voidptr, None)
        return fn._getvalue()

    return codegen


@intrinsic
def law_at(typingctx, address):
    """The law kernel at ``address`` (from :func:`law_address`), as a callable value."""
    if not isinstance(address, types.Integer):
        return None
    return LawFunction(address), _function_codegen(LawFunction)


@intrinsic
def team_at(typingctx, address):
    """The team evaluator at ``address`` (from :func:`team_address`), as a callable value."""
    if not isinstance(address, types.Integer):
        return None
    return TeamFunction(address), _function_codegen(TeamFunction)


def _view(context, builder, src_type, src, start, shape):
    """A view of ``src`` from ``start`` with C-contiguous ``shape``, no reference count."""
    ndim = len(shape)
    out_type = types.Array(src_type.dtype, ndim, "C")
    a = make_array(src_type)(context, builder, src)
    out = make_array(out_type)(context, builder)
    item = context.get_constant(types.intp, context.get_abi_sizeof(a.data.type.pointee))
    strides = [item]
    for extent in reversed(shape[1:]):
        strides.insert(0, builder.mul(strides[0], extent))
    populate_array(
        out,
        data=builder.gep(a.data, [start]),
        shape=list(shape),
        strides=strides,
        itemsize=a.itemsize,
        meminfo=None,
        parent=None,
    )
    return out._getvalue()


def _intps(context, builder, sig, args):
    """The integer arguments after the array, as ``intp`` values."""
    return [
        context.cast(builder, v, t, types.intp) for v, t in zip(args[1:], sig.args[1:], strict=True)
    ]


@intrinsic
def vector(typingctx, a, start, n):
    """``a[start : start + n]`` of a C-contiguous 1-D array, unchecked and free."""
    if not (isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C"):
        return None

    def codegen(context, builder, sig, args):
        start_, n_ = _intps(context, builder, sig, args)
        return _view(context, builder, sig.args[0], args[0], start_, [n_])

    return types.Array(a.dtype, 1, "C")(a, start, n), codegen


@intrinsic
def matrix(typingctx, a, start, rows, cols):
    """``a[start : start + rows * cols]`` of a C-contiguous 1-D array as a (rows, cols)
    C-contiguous matrix, unchecked and free."""
    if not (isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C"):
        return None

    def codegen(context, builder, sig, args):
        start_, r, c = _intps(context, builder, sig, args)
        return _view(context, builder, sig.args[0], args[0], start_, [r, c])

    return types.Array(a.dtype, 2, "C")(a, start, rows, cols), codegen
