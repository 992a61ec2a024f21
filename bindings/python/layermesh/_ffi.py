"""Loading liblayermesh, the function table, status -> exception, progress and Ctrl-C.

Everything here is private; the public API is in layermesh/__init__.py.
"""
from __future__ import annotations

import ctypes
import os
import pathlib
import signal
import socket
import threading
from typing import Any, Callable, Optional

from . import _abi

_HERE = pathlib.Path(__file__).resolve().parent


def _candidates():
    for var in ("LAYERMESH_LIB", "LAYERMESH_LIBRARY"):
        v = os.environ.get(var)
        if v:
            # An explicit override must exist: no silent fallback to another build.
            return [pathlib.Path(v)], var
    names = ["liblayermesh.so", "liblayermesh.dylib", "layermesh.dll"]
    out = [_HERE / n for n in names]
    # A source checkout used without installing (bindings/python on sys.path).
    root = _HERE.parents[2]
    out += [root / "target" / "release" / n for n in names]
    return out, None


def _load():
    paths, var = _candidates()
    for p in paths:
        if p.exists():
            return ctypes.CDLL(str(p)), p
    if var:
        raise ImportError(f"layermesh: {var}={paths[0]} does not exist")
    raise ImportError(
        "layermesh: liblayermesh not found (looked in "
        + ", ".join(str(p) for p in paths)
        + "); set LAYERMESH_LIB=/path/liblayermesh.so or reinstall the package"
    )


lib, LIBRARY_PATH = _load()

for _name, (_restype, _argtypes, _argnames) in _abi.FUNCTIONS.items():
    _f = getattr(lib, _name)
    _f.restype = _restype
    _f.argtypes = _argtypes

if lib.lm_abi_version() != _abi.LM_ABI_VERSION:
    raise ImportError(
        f"layermesh: {LIBRARY_PATH} has ABI version {lib.lm_abi_version()}, "
        f"this package was generated for {_abi.LM_ABI_VERSION}"
    )


# ---------------------------------------------------------------------------------------------
# Errors


class Error(Exception):
    """A failing layermesh call. `status` is the LmStatus value, `status_name` its C name
    ("LM_STATUS_INVALID_MESH"), `function` the C function, `message` the library's message
    (lm_last_error_message), which names the function, the parameter and the element at fault."""

    status: int = -1

    def __init__(self, message: str, function: str = "", status: Optional[int] = None):
        super().__init__(message)
        self.message = message
        self.function = function
        if status is not None:
            self.status = status

    @property
    def status_name(self) -> str:
        return lib.lm_status_name(self.status).decode()


def _class_name(suffix: str) -> str:
    """LM_STATUS_INVALID_MESH -> InvalidMesh; one-word names get "Error": PARSE -> ParseError."""
    words = suffix.split("_")
    name = "".join(w.capitalize() for w in words)
    return name + "Error" if len(words) == 1 else name


# Builtin bases, so that `except ValueError` / `except OSError` / `except MemoryError` also work.
_EXTRA_BASES = {
    "NULL_ARGUMENT": (ValueError,),
    "INVALID_ARGUMENT": (ValueError,),
    "INVALID_MESH": (ValueError,),
    "INVALID_ATLAS": (ValueError,),
    "NOT_MANIFOLD": (ValueError,),
    "OUT_OF_MEMORY": (MemoryError,),
    "IO": (OSError,),
}

STATUS_CLASSES: dict[int, type] = {}
for _k, _v in vars(_abi).items():
    if _k.startswith("LM_STATUS_") and _k != "LM_STATUS_OK":
        _suffix = _k[len("LM_STATUS_"):]
        _cls = type(
            _class_name(_suffix),
            (Error,) + _EXTRA_BASES.get(_suffix, ()),
            {
                "status": _v,
                "__doc__": f"Raised for {_k}.",
                "__init__": Error.__init__,
                "__str__": lambda self: self.message,
                "__module__": "layermesh",
            },
        )
        STATUS_CLASSES[_v] = _cls


def last_error() -> str:
    return lib.lm_last_error_message().decode("utf-8", "replace")


def error(status: int, function: str, message: Optional[str] = None) -> Error:
    cls = STATUS_CLASSES.get(status, Error)
    return cls(last_error() if message is None else message, function, status)


def check(status: int, function: str) -> None:
    """Raises the status's exception (reading the thread-local message at once)."""
    if status != 0:
        raise error(status, function)


def call(name: str, *args: Any) -> None:
    """Calls a status-returning function and raises on failure."""
    check(getattr(lib, name)(*args), name)


# ---------------------------------------------------------------------------------------------
# Progress and cancellation

ProgressCallback = Callable[[float], Any]


class Progress:
    """One cancellable call: the ctypes trampoline given to C as LmProgressFn.

    The trampoline calls `callback(fraction)` (may be None). It returns 1 (cancel) when the
    callback raises (the exception is re-raised after the call), when the callback returns a
    true value (as C: non-zero cancels), or when SIGINT arrived during the call. SIGINT is seen
    through a wakeup file descriptor, so a Ctrl-C is noticed even while the calling (main)
    thread is blocked in C and the callback runs on a worker thread; the Python-level SIGINT
    handler is replaced for the call's duration and the interrupt is raised as
    KeyboardInterrupt once the call returns.
    """

    def __init__(self, callback: Optional[ProgressCallback]):
        self.callback = callback
        self.exception: Optional[BaseException] = None
        self.returned_cancel = False
        self.interrupted = False
        self._lock = threading.Lock()
        self._rsock: Optional[socket.socket] = None
        self._wsock: Optional[socket.socket] = None
        self._old_wakeup = -1
        self._old_handler: Any = None
        self._watching = False
        self.fn = _abi.LmProgressFn(self._trampoline)

    # The trampoline must never raise into C.
    def _trampoline(self, _user, fraction):
        try:
            if self._watching and not self.interrupted:
                self._poll_signal()
            if self.interrupted or self.exception is not None or self.returned_cancel:
                return 1
            if self.callback is not None:
                with self._lock:  # calls are serialized by C; be safe anyway
                    r = self.callback(float(fraction))
                if r:
                    self.returned_cancel = True
                    return 1
            return 0
        except BaseException as e:  # noqa: BLE001 - KeyboardInterrupt included
            self.exception = e
            return 1

    def _poll_signal(self):
        try:
            data = self._rsock.recv(512)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return
        if signal.SIGINT in data:
            self.interrupted = True

    def _on_sigint(self, signum, frame):
        self.interrupted = True

    def __enter__(self):
        # Signals can only be watched from the main thread; elsewhere the callback alone counts.
        if threading.current_thread() is threading.main_thread():
            try:
                handler = signal.getsignal(signal.SIGINT)
                if handler is signal.default_int_handler:
                    self._rsock, self._wsock = socket.socketpair()
                    self._rsock.setblocking(False)
                    self._wsock.setblocking(False)
                    self._old_wakeup = signal.set_wakeup_fd(self._wsock.fileno(), warn_on_full_buffer=False)
                    self._old_handler = signal.signal(signal.SIGINT, self._on_sigint)
                    self._watching = True
            except (ValueError, OSError):
                self._watching = False
        return self

    def __exit__(self, *exc):
        if self._watching:
            signal.signal(signal.SIGINT, self._old_handler)
            signal.set_wakeup_fd(self._old_wakeup)
            self._watching = False
            self._rsock.close()
            self._wsock.close()
        return False

    def finish(self, status: int, function: str) -> None:
        """Raises what the call's status and the trampoline's state call for."""
        if status == _abi.LM_STATUS_CANCELLED:
            if self.exception is not None:
                raise self.exception
            if self.interrupted:
                raise KeyboardInterrupt(f"{function} cancelled by Ctrl-C")
        elif self.interrupted:
            # The call finished before it saw the interrupt: deliver it anyway.
            if status != 0:
                raise error(status, function)
            raise KeyboardInterrupt(f"interrupted during {function}")
        check(status, function)


def run(function: str, progress: Optional[ProgressCallback], make_args: Callable[[Any], tuple]) -> None:
    """Runs a cancellable call: make_args(fn) builds the argument tuple given the LmProgressFn."""
    with Progress(progress) as p:
        status = getattr(lib, function)(*make_args(p.fn))
        # Read the message now (thread-local, overwritten by the next call on this thread).
        msg = last_error() if status != 0 else ""
    if status != 0 and not (status == _abi.LM_STATUS_CANCELLED and (p.exception or p.interrupted)):
        raise error(status, function, msg)
    p.finish(status, function)
