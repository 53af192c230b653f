"""The one place where libsumo or traci is chosen, started and closed.

Everything else in :mod:`bridge.sim` receives a :class:`SumoConnection` and calls
``conn.vehicle.*``, ``conn.simulation.*`` and ``conn.lane.*`` on it, whichever backend
runs underneath. :func:`open_sumo` is a context manager that always closes SUMO, also
when the body raises.

libsumo quirks absorbed here (measured with SUMO 1.28, see DEVELOPERS.md):

* libsumo holds one simulation per process and a second ``start`` silently replaces
  the first: :func:`open_sumo` refuses to open a second libsumo simulation while one is
  open (close the first, or use :meth:`SumoConnection.load` to restart in place).
* ``simulation.step(t)`` takes an *absolute* time: :meth:`SumoConnection.step` always
  advances by exactly one step and returns the new time [s].
* An option given twice on the command line is fatal inside SUMO: :func:`check_args`
  rejects duplicates before SUMO sees them.
* ``traci.start`` sleeps about 1 s in its retry loop: for traci we start the SUMO binary
  ourselves and connect with a short retry interval.
* SUMO errors surface as ``TraCIException``/``FatalTraCIError`` of the backend module:
  :meth:`SumoConnection.step` re-raises them as :class:`SumoError` with the time.
"""

from __future__ import annotations

import contextlib
import io
import socket
import subprocess
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Literal

__all__ = [
    "CONNECTIONS",
    "ConnectionKind",
    "SumoConnection",
    "GUI_BINARY_ENV",
    "SumoError",
    "attach",
    "check_args",
    "gui_binary",
    "open_sumo",
]

ConnectionKind = Literal["libsumo", "traci"]
CONNECTIONS: tuple[str, ...] = ("libsumo", "traci")

_libsumo_open = False  # libsumo: at most one simulation per process
GUI_BINARY_ENV = "QLK_SUMO_GUI"
"""Environment variable naming the GUI binary (default ``sumo-gui``; tests set ``sumo``)."""


class SumoError(RuntimeError):
    """SUMO failed (to start, or during a step); the message says when and why."""


def check_args(args: Sequence[str]) -> list[str]:
    """Validate a SUMO command line (without the binary) and return it as a list.

    Raises:
        TypeError: if an argument is not a string.
        ValueError: if an option is given twice (fatal inside SUMO) or the remote port is
            set (the connection chooses it).
    """
    out: list[str] = []
    seen: set[str] = set()
    for j, a in enumerate(args):
        if not isinstance(a, str):
            raise TypeError(f"sumo args[{j}]: expected str, got {type(a).__name__}")
        if a.startswith("-") and len(a) > 1 and not _is_number(a):
            name = a.lstrip("-").split("=", 1)[0]
            name = _ALIASES.get(name, name)
            if name in seen:
                raise ValueError(f"sumo args: option --{name} given twice (fatal in SUMO)")
            if name == "remote-port":
                raise ValueError("sumo args: --remote-port is chosen by the connection")
            seen.add(name)
        out.append(a)
    return out


_ALIASES = {"c": "configuration-file", "n": "net-file", "r": "route-files", "a": "additional-files"}


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


class _Domain:
    """A backend domain, by the attribute's name: ``conn.vehicle`` is ``conn.api.vehicle``."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, conn: Any, owner: type | None = None) -> Any:
        return self if conn is None else getattr(conn.api, self.name)


@dataclass
class SumoConnection:
    """A running SUMO simulation, reached through libsumo or traci.

    Attributes:
        kind: ``"libsumo"`` or ``"traci"``.
        api: the backend: the ``libsumo`` module or a ``traci.Connection``.
        args: the SUMO command line it was started with (without the binary).
    """

    kind: str
    api: Any
    args: list[str]
    _proc: subprocess.Popen[bytes] | None = None
    _err: Any = None
    _closed: bool = False
    _t: float | None = None  # time before the next step [s] (set by open_sumo and load)
    _owned: bool = True  # False: the caller's simulation (attach): never closed here

    # domains, the same names in libsumo and traci
    vehicle = _Domain()
    """The vehicle domain (``getPosition``, ``setSpeed``, ...)."""
    simulation = _Domain()
    """The simulation domain (``getTime``, ``getDeltaT``, ``convertRoad``, ...)."""
    lane = _Domain()
    """The lane domain."""
    route = _Domain()
    """The route domain."""
    vehicletype = _Domain()
    """The vehicle-type domain."""

    @property
    def exceptions(self) -> tuple[type[BaseException], ...]:
        """The backend's exception types (``TraCIException``, ``FatalTraCIError``)."""
        mod = _backend_module(self.kind)
        return (mod.TraCIException, mod.FatalTraCIError)

    def time(self) -> float:
        """Current simulation time [s]."""
        return float(self.api.simulation.getTime())

    def step_length(self) -> float:
        """Step length [s]."""
        return float(self.api.simulation.getDeltaT())

    def step(self) -> float:
        """Advance exactly one step; return the new time [s].

        Raises:
            SumoError: if SUMO fails during the step (message names the time).
        """
        if self._closed:
            raise SumoError("SUMO connection already closed")
        try:
            self.api.simulationStep()
        except self.exceptions as exc:
            t = self._t if self._t is not None else float("nan")
            raise SumoError(f"SUMO failed in the step from t = {t:.2f} s: {exc}") from exc
        self._t = self.time()
        return self._t

    def version(self) -> str:
        """SUMO's version string, e.g. ``"SUMO 1.28.0"``."""
        return str(self.api.getVersion()[1])

    def load(self, args: Sequence[str]) -> None:
        """Restart the simulation in place with a new command line (no new process)."""
        checked = check_args(args)
        try:
            self.api.load(checked)
        except self.exceptions as exc:
            raise SumoError(f"SUMO failed to load {' '.join(checked)}: {exc}") from exc
        self.args = checked
        self._t = self.time()

    def close(self) -> None:
        """Close the simulation (idempotent); never raises for an already dead SUMO."""
        global _libsumo_open
        if self._closed or not self._owned:
            return
        self._closed = True
        try:
            self.api.close()
        except Exception:  # noqa: BLE001 - SUMO may already be gone; closing must not mask
            pass
        finally:
            if self.kind == "libsumo":
                _libsumo_open = False
            if self._proc is not None:
                if self._proc.poll() is None:
                    self._proc.kill()
                self._proc.wait()
            if self._err is not None:
                self._err.close()


def _stderr_of(conn: SumoConnection) -> str:
    """SUMO's error output of a dead traci process (``""`` for libsumo or a live one)."""
    proc = conn._proc
    if proc is None or conn._err is None:
        return ""
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        return ""
    err = _read_err(conn._err)
    return f" ({err})" if err else ""


def _read_err(fh: Any) -> str:
    try:
        fh.seek(0)
        return str(fh.read().decode(errors="replace").strip())
    except (OSError, ValueError):
        return ""


def _backend_module(kind: str) -> Any:
    if kind == "libsumo":
        import libsumo

        return libsumo
    if kind == "traci":
        import traci

        return traci
    raise ValueError(f"connection: expected one of {CONNECTIONS}, got {kind!r}")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("localhost", 0))
        return int(s.getsockname()[1])


def gui_binary() -> str:
    """The ``sumo-gui`` binary (or what :data:`GUI_BINARY_ENV` names)."""
    import os

    import sumolib

    return os.environ.get(GUI_BINARY_ENV) or str(sumolib.checkBinary("sumo-gui"))


def _start(args: list[str], kind: str, binary: str | None = None) -> SumoConnection:
    global _libsumo_open
    mod = _backend_module(kind)
    if kind == "libsumo":
        if _libsumo_open:
            raise SumoError(
                "a libsumo simulation is already open in this process (libsumo holds one per "
                "process): close it first, use SumoConnection.load, or use worker processes"
            )
        try:
            mod.start(["sumo", *args])
        except (mod.TraCIException, mod.FatalTraCIError) as exc:
            with contextlib.suppress(Exception):
                mod.close()
            raise SumoError(f"SUMO (libsumo) failed to start with {' '.join(args)}: {exc}") from exc
        _libsumo_open = True
        return SumoConnection(kind, mod, args)
    import sumolib

    binary = binary or sumolib.checkBinary("sumo")
    port = _free_port()
    err_file = tempfile.TemporaryFile()  # not a pipe: a chatty SUMO must never block
    proc = subprocess.Popen(
        [binary, *args, "--remote-port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=err_file,
    )
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # traci prints every retry
            api = mod.connect(
                port, numRetries=200, proc=proc, waitBetweenRetries=0.02, label=f"qlk-{port}"
            )
    except Exception as exc:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        msg = _read_err(err_file) or str(exc)
        err_file.close()
        raise SumoError(f"SUMO (traci) failed to start with {' '.join(args)}: {msg}") from exc
    return SumoConnection(kind, api, args, _proc=proc, _err=err_file)


def attach(api: Any) -> SumoConnection:
    """A connection on a simulation the caller started and owns (``close`` leaves it open).

    Args:
        api: the ``libsumo`` module, the ``traci`` module or a ``traci.Connection``, with a
            simulation loaded.

    Raises:
        TypeError: ``api`` is none of these.
        SumoError: no simulation is loaded on it.
    """
    kind = _api_kind(api)
    conn = SumoConnection(kind, api, [], _owned=False)
    try:
        conn._t = conn.time()
        conn.step_length()
    except conn.exceptions as exc:
        raise SumoError(f"{kind}: no simulation is running ({exc}); start SUMO first") from exc
    return conn


def _api_kind(api: Any) -> str:
    name = api.__name__ if isinstance(api, type(contextlib)) else type(api).__module__
    root = str(name).split(".", 1)[0]
    if root in CONNECTIONS:
        return root
    raise TypeError(
        f"sumo: expected the libsumo module, the traci module or a traci.Connection, "
        f"got {type(api).__name__}"
    )


@contextlib.contextmanager
def open_sumo(
    args: Sequence[str],
    *,
    connection: str = "libsumo",
    step_length: float | None = 0.5,
    gui: bool = False,
) -> Iterator[SumoConnection]:
    """Start SUMO, yield the connection, and always close it.

    Args:
        args: SUMO command line without the binary (e.g. from
            ``sumo_scenarios.sumo_args(scenario, seed=..., extra=...)``).
        connection: ``"libsumo"`` (default; about 1 us per call) or ``"traci"``.
        step_length: if given, the step length [s] SUMO must report after starting.
        gui: start :func:`gui_binary` (needs ``connection="traci"``); it starts running at
            once (``--start``) and closes at the end (``--quit-on-end``).

    Raises:
        ValueError: bad ``connection`` or arguments.
        SumoError: SUMO did not start, or runs with another step length.
    """
    if connection not in CONNECTIONS:
        raise ValueError(f"connection: expected one of {CONNECTIONS}, got {connection!r}")
    args = check_args(args)
    binary = None
    if gui:
        if connection != "traci":
            raise ValueError("gui: sumo-gui runs over traci; use connection='traci'")
        binary = gui_binary()
        for opt in ("--start", "--quit-on-end"):
            if opt not in args:
                args += [opt, "true"]
    conn = _start(args, connection, binary)
    try:
        try:
            actual = conn.step_length()
            conn._t = conn.time()
        except conn.exceptions as exc:
            raise SumoError(f"SUMO ({connection}) failed to start with {' '.join(args)}: {exc}"
                            + _stderr_of(conn)) from exc
        if step_length is not None and abs(actual - step_length) > 1e-9:
            raise SumoError(
                f"step length: SUMO runs with {actual} s, expected {step_length} s"
            )
        yield conn
    finally:
        conn.close()
