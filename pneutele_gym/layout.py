"""Every vector layout of the compiled code, declared once by name, and the index constants generated from it.

The kernels work on flat float64 arrays; this module says what each entry of each of them is. The index constants
the compiled code reads (``X_*`` of the plant state, ``P_*`` of the parameters, ``SIG_*`` of the signals,
``INFO_*`` of the info row, ``OBS_*`` of the observation, ``EST_*`` of the estimate, ``C_*`` of the step
configuration, ``G_*`` of the gains, and each layout's length) live in the generated module
:mod:`pneutele_gym._indices`: one constant per entry, named from the entry by its vocabulary's rule
(:func:`vocabularies`, :data:`RULES`), written as plain ``NAME: Final = 3`` lines so numba folds them as constants
and linters and editors see them. After a change of a layout here or of the fields of
:class:`pneutele_gym.params.PneumaticParams`, regenerate it::

    python -m pneutele_gym.layout --write

(``tests/docs/test_layout.py`` fails while the file differs from what this writes.) The cached kernels that folded
an index in are recompiled after a change of the file (their stamp covers it, :mod:`pneutele_gym._kernel_cache`).
The observation kernel loops over
:data:`OBSERVATION`, and the observation tables of the environment's docstring and of docs/environment.md are tested
equal to it. Adding a state or an observation entry touches this module, the physics block that computes it, and
the docs, then the regeneration.

At import it imports nothing from the package (every layer may import it); only the generator reads the
parameters' layout, the fields of :class:`pneutele_gym.params.PneumaticParams` and its derived quantities.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple


def index(names: tuple[str, ...]) -> dict[str, int]:
    """``{name: position}`` of a layout."""
    return {n: i for i, n in enumerate(names)}


#: The plant state (SI units): name, unit, meaning. The first six are the paper's (eq. 29), the master follows.
STATE: tuple[tuple[str, str, str], ...] = (
    ("x_s", "m", "slave (piston) position, 0 <= x_s <= L"),
    ("v_s", "m/s", "slave velocity"),
    ("P1", "Pa", "absolute pressure in chamber 1"),
    ("P2", "Pa", "absolute pressure in chamber 2"),
    ("x_v", "m", "valve spool displacement"),
    ("z", "m", "LuGre mean bristle deflection"),
    ("x_m", "m", "master position"),
    ("v_m", "m/s", "master velocity"),
)
STATE_NAMES = tuple(f[0] for f in STATE)

#: The sampled closed loop's state (``PneumaticTeleopEnv.get_state``, ideal loop): the plant state, then the
#: controller's memory. Name and typical magnitude (the finite-difference scale of ``state_scales()``).
LOOP_STATE: tuple[tuple[str, float], ...] = (
    ("x_s", 1e-3), ("v_s", 1e-2), ("P1", 1e4), ("P2", 1e4), ("x_v", 1e-5), ("z", 1e-5), ("x_m", 1e-3),
    ("v_m", 1e-2), ("int_e", 1e-5), ("u_prev", 0.1),
)

#: The signals of one copy at a sample (``CopyBuffers.sig``): what the environment reports, from which the
#: observation and the info row are built. Name, unit, meaning.
SIGNALS: tuple[tuple[str, str, str], ...] = (
    ("x_s", "m", "slave position"),
    ("v_s", "m/s", "slave velocity"),
    ("a_s", "m/s^2", "slave acceleration"),
    ("P1", "Pa", "chamber 1 pressure"),
    ("P2", "Pa", "chamber 2 pressure"),
    ("x_v", "m", "spool position"),
    ("z", "m", "LuGre bristle deflection"),
    ("x_m", "m", "master position"),
    ("v_m", "m/s", "master velocity"),
    ("a_m", "m/s^2", "master acceleration"),
    ("F_ext", "N", "force of the environment on the slave"),
    ("F_m", "N", "force rendered to the operator's hand"),
    ("F_h", "N", "the operator's force"),
    ("F_env_master", "N", "force the environment would exert at the master's position"),
    ("u_smc", "V", "SMC command, saturated, about the neutral"),
    ("u_smc_raw", "V", "SMC command before saturation, about the neutral"),
    ("S", "m/s^2", "SMC sliding variable (eq. 37)"),
    ("int_e", "m s", "the controller's integral of the error"),
    ("e", "m", "tracking error x_s - x_m"),
    ("stop_hits", "", "substeps of the last period in which an end stop was hit"),
    ("e_dot", "m/s", "error rate v_s - v_m"),
    ("u_prev", "V", "command applied over the last period, about the neutral"),
)
SIGNAL_NAMES = tuple(f[0] for f in SIGNALS)

#: Keys of the environments' ``info`` (in this order; values in an info row, ``CopyBuffers.info``).
INFO_NAMES: tuple[str, ...] = (
    "t", "x_m", "x_s", "v_m", "v_s", "a_m", "a_s", "P1", "P2", "x_v", "z", "F_ext", "F_m", "F_h", "F_env_master",
    "u_smc", "u_smc_raw", "u_applied", "S", "int_e", "e", "x_d", "stop_hits",
)

#: The observation of ``PneumaticTeleop-v0``: name, the signal it scales, unit, meaning and scaling, bound of the
#: Box (|obs| <= bound). Each entry is ``(signal - offset) / scale``, with (offset, scale) from
#: :data:`OBSERVATION_SCALING` (:func:`pneutele_gym.envs.observation.obs_offset_scale`).
OBSERVATION: tuple[tuple[str, str, str, str, float], ...] = (
    ("e", "e", "m", "tracking error e = x_s - x_m, scale 1 cm", 100.0),
    ("e_dot", "e_dot", "m/s", "error rate, scale 0.1 m/s", 1.0e3),
    ("x_m", "x_m", "m", "master position, (x_m - L/2) / (L/2)", 10.0),
    ("v_m", "v_m", "m/s", "master velocity, scale 0.5 m/s", 200.0),
    ("a_m", "a_m", "m/s^2", "master acceleration, scale 5 m/s^2", 1.0e5),
    ("x_s", "x_s", "m", "slave position, (x_s - L/2) / (L/2)", 1.0),
    ("v_s", "v_s", "m/s", "slave velocity, scale 0.5 m/s", 200.0),
    ("P1", "P1", "Pa", "chamber 1 pressure, (P1 - (P_s + P_a)/2) / ((P_s - P_a)/2)", 10.0),
    ("P2", "P2", "Pa", "chamber 2 pressure, same scaling as P1", 10.0),
    ("x_v", "x_v", "m", "spool position / (K_v u_max)", 2.0),
    ("F_ext", "F_ext", "N", "force of the environment on the slave, scale 100 N", 1.0e5),
    ("S", "S", "m/s^2", "SMC sliding variable S (eq. 37), scale 1 m/s^2", 1.0e9),
    ("int_e", "int_e", "m s", "integral of the error, scale 1e-4 m s", 1.0e9),
    ("u_smc", "u_smc", "V", "SMC command at this sample, saturated, (u - 5 V) / 5 V", 1.0),
    ("u_prev", "u_prev", "V", "command applied over the last period, (u - 5 V) / 5 V", 1.0),
)
OBSERVATION_NAMES = tuple(f[0] for f in OBSERVATION)


def _half_stroke(p: Any) -> tuple[float, float]:
    return 0.5 * p.L, 0.5 * p.L


def _pressure(p: Any) -> tuple[float, float]:
    return 0.5 * (p.P_s + p.P_a), 0.5 * (p.P_s - p.P_a)


def _command(p: Any) -> tuple[float, float]:
    return 0.0, p.u_max


#: (offset, scale) of each observation entry as a function of the parameters the controller knows
#: (``PneumaticParams``), by name.
OBSERVATION_SCALING: dict[str, Callable[[Any], tuple[float, float]]] = {
    "e": lambda p: (0.0, 1e-2),
    "e_dot": lambda p: (0.0, 0.1),
    "x_m": _half_stroke,
    "v_m": lambda p: (0.0, 0.5),
    "a_m": lambda p: (0.0, 5.0),
    "x_s": _half_stroke,
    "v_s": lambda p: (0.0, 0.5),
    "P1": _pressure,
    "P2": _pressure,
    "x_v": lambda p: (0.0, p.K_v * p.u_max),
    "F_ext": lambda p: (0.0, 100.0),
    "S": lambda p: (0.0, 1.0),
    "int_e": lambda p: (0.0, 1e-4),
    "u_smc": _command,
    "u_prev": _command,
}

#: The per-step configuration of a copy (``StepModel.cfg``, built by :func:`pneutele_gym.envs.kernel.step_config`).
CONFIG: tuple[str, ...] = (
    "dt", "mode", "residual_scale", "w_tracking", "w_chattering", "w_transparency", "s_tracking", "s_chattering",
    "s_transparency",
)

#: The SMC's gains (``SMCGains.as_array()``).
GAINS: tuple[str, ...] = ("delta", "K_rb", "a", "phi")

#: The estimator's output and the exact sampled signals in its layout (``estimation.EST``).
ESTIMATE: tuple[str, ...] = ("x_s", "v_s", "a_s", "x_m", "v_m", "a_m", "j_m", "P1", "P2", "F_ext", "dF_ext")

class Vocabulary(NamedTuple):
    """The index constants of one layout: ``prefix + rule(name)`` for each entry, and ``length`` its length."""

    prefix: str  #: e.g. ``"X_"``
    length: str  #: name of the layout's length, e.g. ``"NX"``
    rule: str  #: ``"symbol"``, ``"word"`` or ``"field"`` (:data:`RULES`)
    names: tuple[str, ...]  #: the entries, in array order
    what: str  #: one line for the generated module


#: How an entry's declared name becomes its constant's suffix. ``symbol``: a physical symbol, the subscript's
#: underscore dropped and upper case (``x_s`` -> ``XS``, ``F_env_master`` -> ``FENVMASTER``); ``word``: a name in
#: words, upper case (``residual_scale`` -> ``RESIDUAL_SCALE``); ``field``: the field's name as it is (the
#: parameters, whose names differ by case only: ``b`` and ``B``, ``A`` and ``P_a``).
RULES: dict[str, Callable[[str], str]] = {
    "symbol": lambda n: n.replace("_", "").upper(),
    "word": str.upper,
    "field": lambda n: n,
}


def _param_names() -> tuple[str, ...]:
    """The parameters' array layout: the fields of ``PneumaticParams``, then its derived quantities."""
    from pneutele_gym import params  # the generator only: this module imports nothing of the package at import

    return params.PARAM_LAYOUT


def vocabularies() -> dict[str, Vocabulary]:
    """Every index vocabulary of the compiled code, by layout, each with its one naming rule."""
    return {
        "state": Vocabulary("X_", "NX", "symbol", STATE_NAMES, "the plant state (STATE)"),
        "params": Vocabulary("P_", "N_PARAMS", "field", _param_names(),
                             "the parameters (PneumaticParams.as_array(): its fields, then params.DERIVED)"),
        "signals": Vocabulary("SIG_", "N_SIG", "symbol", SIGNAL_NAMES, "the signals of a copy (SIGNALS)"),
        "info": Vocabulary("INFO_", "N_INFO", "symbol", INFO_NAMES, "the info row (INFO_NAMES)"),
        "observation": Vocabulary("OBS_", "N_OBS", "symbol", OBSERVATION_NAMES, "the observation (OBSERVATION)"),
        "estimate": Vocabulary("EST_", "N_EST", "symbol", ESTIMATE, "the estimator's output (ESTIMATE)"),
        "config": Vocabulary("C_", "N_CFG", "word", CONFIG, "the per-step configuration of a copy (CONFIG)"),
        "gains": Vocabulary("G_", "N_GAINS", "word", GAINS, "the SMC's gains (SMCGains.as_array(), GAINS)"),
    }


def constants(voc: dict[str, Vocabulary] | None = None) -> dict[str, int]:
    """``{constant: value}`` of every vocabulary (the entries' indices and each layout's length), in the generated
    module's order; ValueError if two entries of the package get the same name."""
    out: dict[str, int] = {}
    for v in (vocabularies() if voc is None else voc).values():
        rule = RULES[v.rule]
        for name, i in [(v.prefix + rule(n), i) for i, n in enumerate(v.names)] + [(v.length, len(v.names))]:
            if not name.isidentifier() or name in out:
                raise ValueError(f"index constant {name!r} ({v.what}) is not a new identifier")
            out[name] = i
    return out


GENERATED = Path(__file__).with_name("_indices.py")  #: the generated module


def render() -> str:
    """The text of :data:`GENERATED` for the present layouts."""
    voc = vocabularies()
    values = constants(voc)
    lines = [
        '"""Index constants of every vector layout of the compiled code. GENERATED: do not edit.',
        "",
        "Written by ``python -m pneutele_gym.layout --write`` from the layouts of :mod:`pneutele_gym.layout` and the",
        "fields of :class:`pneutele_gym.params.PneumaticParams`; ``tests/docs/test_layout.py`` fails when this file",
        "differs from what the generator writes. One constant per entry, named by its vocabulary's rule",
        "(:data:`pneutele_gym.layout.RULES`), and each layout's length. Plain module-level ints, which numba folds",
        "into the compiled code as constants.",
        '"""',
        "",
        "from typing import Final",
    ]
    for v in voc.values():
        rule = RULES[v.rule]
        lines += ["", f"# {v.what}: {v.prefix}<{v.rule}>"]
        lines += [f"{v.prefix + rule(n)}: Final = {values[v.prefix + rule(n)]}  # {n}" for n in v.names]
        lines.append(f"{v.length}: Final = {values[v.length]}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """``python -m pneutele_gym.layout [--write | --check]``: print, write or check the generated module."""
    ap = argparse.ArgumentParser(prog="python -m pneutele_gym.layout", description=main.__doc__)
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--write", action="store_true", help=f"write {GENERATED.name} next to this module")
    group.add_argument("--check", action="store_true", help=f"exit 1 if {GENERATED.name} is not up to date")
    args = ap.parse_args(argv)
    text = render()
    if args.write:
        GENERATED.write_text(text, encoding="utf-8")
        print(f"wrote {GENERATED}")
    elif args.check:
        same = GENERATED.is_file() and GENERATED.read_text(encoding="utf-8") == text
        print(f"{GENERATED} is {'up to date' if same else 'out of date: run python -m pneutele_gym.layout --write'}")
        return 0 if same else 1
    else:
        sys.stdout.write(text)
    return 0


__all__ = [
    "index", "STATE", "STATE_NAMES", "LOOP_STATE", "OBSERVATION_SCALING", "SIGNALS", "SIGNAL_NAMES", "INFO_NAMES",
    "OBSERVATION", "OBSERVATION_NAMES", "CONFIG", "GAINS", "ESTIMATE", "Vocabulary", "RULES", "vocabularies",
    "constants", "render", "GENERATED", "main",
]

if __name__ == "__main__":
    raise SystemExit(main())
