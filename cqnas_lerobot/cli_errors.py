"""One-line errors for the console scripts (cqnas-train, cqnas-datagen).

draccus wraps a config's own check (`ValueError` in `__post_init__`) in a ParsingError ("Couldn't instantiate
class ...") and, inside an optional field, again in a DecodingError ("Could not decode the value into any of
the given types"), so the reason that names the field and the fix sits at the bottom of the exception chain.
`report` prints that reason as the last line, without a traceback; `CQNAS_TRACEBACK=1` shows the whole chain.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable

from draccus.utils import DecodingError, DraccusException

TRACEBACK_ENV = "CQNAS_TRACEBACK"


class UserError(RuntimeError):
    """Something the user asked for cannot be done; the message says why and what to do instead."""


# What bad input raises while a run is being set up (parsing, validation, opening the dataset and envs).
SETUP_ERRORS = (
    DraccusException,
    argparse.ArgumentError,
    ValueError,
    FileExistsError,
    FileNotFoundError,
    NotADirectoryError,
    UserError,
)


def exception_chain(exc: BaseException) -> list[BaseException]:
    """`exc`, then what caused it (`raise ... from`, else the exception being handled), to the root."""
    chain, seen = [exc], {id(exc)}
    while (nxt := chain[-1].__cause__ or chain[-1].__context__) is not None and id(nxt) not in seen:
        chain.append(nxt)
        seen.add(id(nxt))
    return chain


def one_line_reason(exc: BaseException) -> str:
    """The message that says why, on one line: below draccus's wrappers (a DecodingError already names the
    field: "`batch_size`: Couldn't parse 'abc' into an int"; a ParsingError only says "Couldn't instantiate
    class ...", so its cause says why); an exception not raised by draccus speaks for itself."""
    chain = exception_chain(exc)
    draccus_errors = [i for i, e in enumerate(chain) if isinstance(e, DraccusException)]
    reason = chain[0]
    if draccus_errors:
        last = draccus_errors[-1]
        reason = (
            chain[last]
            if isinstance(chain[last], DecodingError) or last + 1 == len(chain)
            else chain[last + 1]
        )
    text = str(reason) or type(reason).__name__
    if isinstance(reason, KeyError | TypeError | AttributeError):  # their text alone is unclear
        text = f"{type(reason).__name__}: {text}"
    path = next((e.key_path for e in chain if isinstance(e, DecodingError) and e.key_path), None)
    if path and not text.startswith("`") and ".".join(path) not in text:
        text = f"`{'.'.join(path)}`: {text}"
    return " ".join(line.strip() for line in text.splitlines() if line.strip())


def report(exc: BaseException, prog: str) -> int:
    """Print the reason as the last line on stderr; returns the exit code (1)."""
    if os.environ.get(TRACEBACK_ENV):
        import traceback

        traceback.print_exception(exc)
    print(f"{prog}: error: {one_line_reason(exc)}", file=sys.stderr, flush=True)
    return 1


def run_reporting[T](fn: Callable[[], T], prog: str, errors: tuple[type[BaseException], ...]) -> T:
    """`fn()`; an exception of `errors` ends the process with its one-line reason (exit code 1)."""
    try:
        return fn()
    except errors as exc:
        sys.exit(report(exc, prog))
