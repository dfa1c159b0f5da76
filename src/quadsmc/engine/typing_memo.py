"""A memo for numba's resolution of function types: the same call typed once per process.

Compiling a generated kernel is mostly numba's own front end, not LLVM: in a profile of the
default scenario's kernel (cProfile, 3,274 statements, 14 s without the profiler) type
inference and lowering are three quarters of it, and typing each `a * b` walks every template
registered for `operator.mul` (the array operators' ufunc-loop search included) for the same
`(float64, float64)` answer, thousands of times. numba keeps no memo of that answer
(`BaseFunction.get_call_type` resolves the templates on every call), so one is added here,
keyed by the function type, the typing context and the argument types.

What it leaves alone, so that the memo can only return what numba would have: calls with
keyword arguments, and calls with a literal or poisoned argument (literal dispatch may pick a
template by value and retry unliteral); failures are not memoised (they raise as before). A
function type with a new template is a new type, so a memo entry never outlives the
templates that produced it. The compiled code is unchanged: the memo returns the signature
and implementation key the first resolution produced, which is all lowering reads.

`install()` is idempotent and does nothing if numba's method is not the one this was written
against (its parameters changed), or when QUADSMC_TYPING_MEMO=0.
"""

from __future__ import annotations

import inspect
import os

_installed = False
_stats = {"entries": 0, "hits": 0}


def stats() -> dict[str, int]:
    """How many resolutions the memo holds, and how many calls it answered."""
    return dict(_stats)


def install() -> bool:
    """Memoise numba's function-type resolution in this process; True if it is on."""
    global _installed
    if _installed:
        return True
    if os.environ.get("QUADSMC_TYPING_MEMO", "1") == "0":
        return False
    from numba.core import types
    from numba.core.types import functions

    original = functions.BaseFunction.get_call_type
    if list(inspect.signature(original).parameters) != ["self", "context", "args", "kws"]:
        return False  # pragma: no cover - a numba this was not written against
    memo: dict = {}
    unmemoised = (types.Literal, types.Poison)

    def get_call_type(self, context, args, kws):  # noqa: ANN001, ANN202 - numba's signature
        if kws or any(isinstance(a, unmemoised) for a in args):
            return original(self, context, args, kws)
        key = (self, context, args)
        try:
            sig, impl_key = memo[key]
        except KeyError:
            sig = original(self, context, args, kws)
            if sig is not None:
                memo[key] = (sig, self._impl_keys.get(sig.args))
                _stats["entries"] += 1
            return sig
        except TypeError:  # an argument type that cannot be hashed
            return original(self, context, args, kws)
        _stats["hits"] += 1
        if impl_key is not None:
            # lowering looks the implementation up here; it is the same object unless the
            # type was rebuilt, in which case the key is put back as resolution would
            self._impl_keys.setdefault(sig.args, impl_key)
        return sig

    get_call_type.__wrapped__ = original  # type: ignore[attr-defined]
    functions.BaseFunction.get_call_type = get_call_type
    _installed = True
    return True
