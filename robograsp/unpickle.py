"""Why a weights-only load refused a file, in words for an error message.

`torch.load(weights_only=True)` (and Ultralytics' safe loader built on it) raise
`pickle.UnpicklingError` for any pickle that names a callable outside their allow-list:
the attacker's `os.system` as much as an unknown class. The message names the global it
refused, or the pickle content it cannot check; the file is never unpickled further.
"""

from __future__ import annotations

import pickle
import re


def refusal(exc: BaseException) -> str | None:
    """The reason, if `exc` (or an exception it was raised from) is such a refusal:
    "unpickling it would call posix.system", or "the safe unpickler cannot check it:
    Unsupported operand 149". None for any other failure (a truncated file, I/O)."""
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, pickle.UnpicklingError):
            text = str(seen)
            called = re.search(r"unsupported GLOBAL ([\w.]+)", text, re.IGNORECASE)
            if called:
                return f"unpickling it would call {called.group(1)}"
            other = re.search(r"(Unsupported [^\n]+)", text)
            return ("the safe unpickler cannot check it: "
                    + (other.group(1).strip() if other else "not a pickle of tensors"))
        seen = seen.__cause__ or seen.__context__
    return None
