"""What the commands share: the walker options, their parsing, the up-front checks and one-line errors.

Every command that simulates a walker (``walk``, ``gait``, ``reproduce``, ``sweep``) takes the same
walker options, defined once here by :func:`add_walker_options`:

* ``--set A|B``: the lab's parameter set (:func:`jaxwalk.presets.from_lab_factors`);
* ``--param NAME=VALUE`` (repeatable): change one :class:`~jaxwalk.params.WalkerParams` field, named
  and in the units of the sweep's axes (:func:`jaxwalk.sweep_spec.axis_target`: SI units, ``*_deg``
  for an angle field in degrees, ``v1,v2,...`` for a vector field); an unknown name suggests the
  nearest ones. On ``sweep`` a list or range (``v1,v2,...``, ``start:stop:num``) sweeps the field;
* ``--kneecap paper|push-only``: the kneecap law (:data:`KNEECAP_LAWS`): the paper's
  (``kneecap_pull=True``, :class:`~jaxwalk.params.WalkerConfig`'s default) or push-only with the
  scuffing gate (``kneecap_pull=False, scuff_gate=True``).

Bad input is found before anything is compiled: every handler checks its flags first (the
``check_*`` helpers raise :class:`BadInput` with a message naming the flag), creates its output
folder (:func:`make_out_dir`), and only then simulates. :func:`fail` prints the one-line
``jaxwalk CMD: error: ...`` and returns exit status 2; argparse's own errors (a bad number, an unknown
choice) come out the same way through :class:`Parser`.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import re
import sys
import tempfile
from pathlib import Path

from jaxwalk import presets
from jaxwalk.params import WalkerConfig, WalkerParams

#: --kneecap choices -> WalkerConfig fields: the paper's law (the default walker), or push-only with the
#: scuffing gate its four-bar swing foot needs (it grazes the ground and trips without it)
KNEECAP_LAWS = {
    "paper": dict(kneecap_pull=True, scuff_gate=False),
    "push-only": dict(kneecap_pull=False, scuff_gate=True),
}
_FOURBAR_FIELDS = ("b1", "b2", "b3", "b4", "l_1t", "l_3f", "theta_bf", "theta_bt")


class BadInput(ValueError):
    """Bad command-line input; the message names the flag."""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line, ``PROG: error: MESSAGE (see PROG --help)``, status 2."""

    def error(self, message: str):
        commands = [a for a in self._actions if isinstance(a, argparse._SubParsersAction)]
        if commands and "command" in message:
            message += f" (one of {', '.join(commands[0].choices)})"
        self.exit(2, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")


class _Formatter(argparse.HelpFormatter):
    """Wraps text as usual, but keeps indented lines (the examples of an epilog) as they are."""

    def _fill_text(self, text, width, indent):
        return "\n".join(
            line if line.startswith("  ") else super(_Formatter, self)._fill_text(line, width, indent)
            for line in text.splitlines()
        )


def add_command(subparsers, name: str, *, help: str, description: str, examples: tuple[str, ...]):
    """``subparsers.add_parser(name, ...)`` with ``examples`` (command lines) in the ``--help`` epilog."""
    epilog = "examples:\n" + "\n".join(f"  {e}" for e in examples)
    return subparsers.add_parser(
        name, help=help, description=description, epilog=epilog, formatter_class=_Formatter
    )


def one_line(message: str) -> str:
    """``message`` on one line (newlines become "; ")."""
    return "; ".join(part.strip() for part in str(message).splitlines() if part.strip())


def fail(command: str, message: str) -> int:
    """Print ``jaxwalk COMMAND: error: MESSAGE`` (one line) to stderr; returns the exit status 2."""
    print(f"jaxwalk {command}: error: {one_line(message)}", file=sys.stderr)
    return 2


def status_words(message: str) -> str:
    """A message with a bare simulator status code, e.g. "fell while settling (4)", in words."""
    from jaxwalk.simulate import describe_status

    return re.sub(r"\((?:status )?(\d+)\)$", lambda m: f"({describe_status(int(m.group(1)))})", message)


# ---------------------------------------------------------------------------------------------
# checks
# ---------------------------------------------------------------------------------------------


def check_at_least(value, minimum: int, flag: str) -> None:
    """``value`` (an int, or None when not given) is at least ``minimum``."""
    if value is not None and value < minimum:
        raise BadInput(f"{flag} must be at least {minimum}, got {value}")


def check_positive(value, flag: str, unit: str = "") -> None:
    """``value`` (a float, or None when not given) is finite and > 0."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise BadInput(f"{flag} must be a positive number{f' [{unit}]' if unit else ''}, got {value}")


def check_finite(value, flag: str) -> None:
    """``value`` (a float, a list of floats, or None) is finite."""
    values = value if isinstance(value, list | tuple) else [value]
    if any(v is not None and not math.isfinite(v) for v in values):
        raise BadInput(f"{flag} must be finite, got {value}")


def check_out_path(path, flag: str = "--out") -> Path:
    """``path`` can be a folder: it is one, or it does not exist and its nearest existing parent is one."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise BadInput(f"{flag} {path}: exists and is not a folder")
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise BadInput(f"{flag} {path}: {parent} is not a folder")
    return path


def make_out_dir(path, flag: str = "--out") -> Path:
    """Check ``path`` (:func:`check_out_path`), create the folder and check that a file can be written in it.

    The last of a command's up-front checks (it is the only one that changes anything on disk).
    """
    path = check_out_path(path, flag)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as e:
        raise BadInput(f"{flag} {path}: cannot write there ({e.strerror or e})") from None
    return path


# ---------------------------------------------------------------------------------------------
# the walker options
# ---------------------------------------------------------------------------------------------


def default_kneecap() -> str:
    """The --kneecap choice that :class:`WalkerConfig`'s defaults correspond to."""
    defaults = {f.name: f.default for f in dataclasses.fields(WalkerConfig)}
    return next(name for name, kw in KNEECAP_LAWS.items() if all(defaults[k] == v for k, v in kw.items()))


def add_set_option(parser: argparse.ArgumentParser, default: str | None = "A") -> None:
    """Add ``--set A|B`` (``args.param_set``), the lab's parameter set."""
    parser.add_argument(
        "--set",
        dest="param_set",
        choices=sorted(presets.LAB_FACTORS),
        default=default,
        help="the lab's parameter set (A: scaled to 6 kg, 0.6 m, the default; B: the built robot)",
    )


def add_walker_options(parser: argparse.ArgumentParser, *, sweep: bool = False) -> None:
    """Add ``--set``, ``--param NAME=VALUE`` and ``--kneecap`` (``sweep``: also ``--fixed``, no defaults).

    Defaults: set A, no changed parameter, :class:`WalkerConfig`'s kneecap law. With ``sweep=True``
    ``--set`` and ``--kneecap`` default to None (the sweep file decides, else those defaults), a
    ``--param`` with a list or range is a swept axis, and ``--fixed NAME=VALUE`` always fixes.
    """
    add_set_option(parser, default=None if sweep else "A")
    values = "NAME=VALUE|NAME=v1,v2,...|NAME=start:stop:num" if sweep else "NAME=VALUE"
    swept = "; a list or range (inclusive) sweeps it" if sweep else ""
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        metavar=values if not sweep else "NAME=SPEC",
        help=f"set a WalkerParams field (SI units, NAME_deg for an angle in degrees, v1,v2 for a vector; "
        f"jaxwalk params lists them){swept}; repeatable",
    )
    if sweep:
        parser.add_argument(
            "--fixed",
            action="append",
            default=[],
            metavar="NAME=VALUE",
            help="set a WalkerParams field for every member (as --param with one value); repeatable",
        )
    parser.add_argument(
        "--kneecap",
        choices=tuple(KNEECAP_LAWS),
        default=None,
        help="kneecap law: paper (the paper's and lab's: the damper may pull while the knee leaves the "
        "stop) or push-only (torque clamped at zero, with the swing-foot scuffing gate); "
        f"default {default_kneecap()}",
    )


def parse_assignment(text: str, flag: str) -> tuple[str, str]:
    """``NAME=VALUE`` -> (name, value text); :class:`BadInput` naming ``flag`` otherwise."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip() or not value.strip():
        raise BadInput(f"{flag} expects NAME=VALUE, got {text!r}")
    return name.strip(), value.strip()


def parse_values(spec: str) -> list[float]:
    """``start:stop:num`` (inclusive linspace), ``v1,v2,...`` or one value -> a list of floats."""
    import numpy as np

    try:
        if ":" in spec:
            start, stop, num = spec.split(":")
            if int(num) < 1:
                raise ValueError
            return np.linspace(float(start), float(stop), int(num)).tolist()
        return [float(v) for v in spec.split(",")]
    except ValueError:
        raise BadInput(f"bad values {spec!r}: use start:stop:num, v1,v2,... or one number") from None


def parse_fixed(text: str, flag: str) -> tuple[str, float | list[float]]:
    """One ``NAME=VALUE`` of ``--param`` / ``--fixed``: (name, a number or, for a vector, a list)."""
    name, value = parse_assignment(text, flag)
    if ":" in value:
        raise BadInput(f"{flag} {text}: give one value (or v1,v2,... for a vector field), not a range")
    try:
        vals = parse_values(value)
    except BadInput as e:
        raise BadInput(f"{flag} {text}: {e}") from None
    check_finite(vals, f"{flag} {name}")
    return name, vals[0] if len(vals) == 1 else vals


def apply_params(base: WalkerParams, texts, flag: str = "--param", what: str = "parameter", forbid=None):
    """``base`` with the ``NAME=VALUE`` changes of ``texts``; returns (params, field -> flag text).

    Args:
        forbid: field -> reason, for fields the command sets by a flag of its own (e.g. the slope).
    """
    from jaxwalk.sweep_spec import axis_target, fixed_params

    blame = {}
    for text in texts:
        name, value = parse_fixed(text, flag)
        try:
            field = axis_target(name, what, state=False).field
            if field in (forbid or {}):
                raise BadInput(f"{flag} {text}: {forbid[field]}")
            base = fixed_params(base, {name: value}, what)
        except BadInput:
            raise
        except ValueError as e:
            raise BadInput(f"{flag} {text}: {e}") from None
        blame[field] = f"{flag} {text}"
    return base, blame


def walker_params(args, slope_deg: float = -1.0, forbid=None) -> tuple[WalkerParams, dict]:
    """The parameter set ``args.param_set`` at ``slope_deg`` with ``args.param`` applied.

    Returns:
        (params, blame): ``blame`` maps each changed field to the flag that changed it, for
        :func:`check_walker`'s messages.
    """
    return apply_params(presets.default_params(slope_deg, args.param_set), args.param, forbid=forbid)


def walker_config(args, knee: str, **kw) -> WalkerConfig:
    """``WalkerConfig(knee=knee, ...)`` with ``args.kneecap``'s law (:data:`KNEECAP_LAWS`; None: default)."""
    if getattr(args, "kneecap", None) is not None:
        kw.update(KNEECAP_LAWS[args.kneecap])
    return WalkerConfig(knee=knee, **kw)


def check_walker(p: WalkerParams, config: WalkerConfig, blame: dict) -> WalkerParams:
    """:func:`jaxwalk.validate.validate`, its message prefixed with the flag that set the field at fault.

    ``blame`` maps fields to flag texts (e.g. ``{"slope": "--slope 40"}``); a four-bar that does not
    assemble blames the flags that changed its geometry.
    """
    from jaxwalk.validate import validate

    try:
        return validate(p, config)
    except ValueError as e:
        msg = str(e)
        m = re.search(r"WalkerParams\.(\w+)", msg)
        fields = [m.group(1)] if m else []
        if msg.startswith("four-bar"):
            fields = [f for f in _FOURBAR_FIELDS if f in blame]
        flags = [blame[f] for f in fields if f in blame]
        if not flags:  # the built-in sets are valid: a field derived from a changed one is at fault
            flags = [v for v in blame.values() if v.startswith(("--param", "--dt"))]
        raise BadInput(f"{', '.join(flags)}: {msg}" if flags else msg) from None


def add_cpu_devices(parser, what: str) -> None:
    """The ``--cpu-devices N`` option (default: every core; see :func:`split_cpu`)."""
    parser.add_argument(
        "--cpu-devices",
        type=int,
        default=None,
        help=f"split the CPU into this many host devices, {what} (default: the number of cores; "
        "1 = off; ignored when XLA_FLAGS already sets a device count)",
    )


def split_cpu(n: int | None) -> None:
    """Expose the CPU as ``n`` host devices (default: the cores this process may use) for batched work.

    A single CPU device runs a batched simulation on one core (its small per-member operations do not
    use XLA's intra-op threads): two forced host devices on a 2-core machine gave 1.91x with the
    second core free (benchmarks/sweep.py; nothing when other work keeps it busy). Sets
    ``--xla_force_host_platform_device_count`` in ``XLA_FLAGS``, which takes effect only before JAX
    starts its backend (true when a command starts); left alone when the backend is running already
    (a command called in-process, as the tests do: the flag would only leak into subprocesses) or when
    the user's XLA_FLAGS set a device count. Computations that are not split run on the first device.
    """
    from jaxwalk._xla import _backend_running, usable_cores

    n = usable_cores() if n is None else n
    flags = os.environ.get("XLA_FLAGS", "")
    if n > 1 and "xla_force_host_platform_device_count" not in flags and not _backend_running():
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
