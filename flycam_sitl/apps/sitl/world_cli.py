"""The ``sitl`` options of the world (docs/world.md): parsing into a WorldSpec and back into arguments."""

from __future__ import annotations

import argparse

from flycam_sitl.adapters.config.world import FailsafeClock, NoisePreset, Realism, WorldSpec
from flycam_sitl.adapters.mavlink.link_faults import LinkFaultSpec
from flycam_sitl.apps import cli_types as ct

_PCT = ct.number(0.0, 100.0, unit="%")
_MS = ct.number(0.0, 10_000.0, unit="ms")
_LINK_OPTIONS = (("--link-loss", "loss_pct", "datagrams lost on every link, each direction (%%)"),
                 ("--link-latency", "latency_ms", "latency of every link (ms of sim time)"),
                 ("--link-jitter", "jitter_ms", "extra latency U(0, JITTER) per datagram (ms)"),
                 ("--link-duplicate", "duplicate_pct", "datagrams delivered twice (%%)"),
                 ("--link-reorder", "reorder_pct", "datagrams held back 30 ms so that later ones overtake (%%)"))


def _noise(text: str) -> NoisePreset:
    try:
        return NoisePreset.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _failsafe_clock(text: str) -> FailsafeClock:
    try:
        return FailsafeClock.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _realism(text: str) -> Realism:
    try:
        return Realism.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


#: the options a --realism preset sets unless given: (option dest, WorldSpec field)
_PRESET_DESTS = (("clock_offsets", "clock_offset_s"), ("clock_drift_ppm", "clock_drift_ppm"),
                 ("home_alt_bias", "home_alt_bias_m"), ("noise", "noise"), ("failsafe_clock", "failsafe_clock"),
                 ("px4_param_interval", "px4_param_interval_s"))  # fmt: skip


def add_world_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("world (docs/world.md; per vehicle: the SIM_* parameters)")
    g.add_argument("--wind", type=ct.triple("N,E,D wind in m/s"), default=(0.0, 0.0, 0.0), metavar="N,E,D",
                   help="mean wind (velocity of the air, NED m/s)")
    g.add_argument("--gusts", type=ct.number(0.0, 20.0, unit="m/s"), default=0.0, metavar="SIGMA",
                   help="gust standard deviation (m/s, Gauss-Markov; vertical half of it)")
    g.add_argument("--gust-tau", type=ct.number(0.01, 600.0, unit="s"), default=2.0, metavar="S",
                   help="gust correlation time (s)")
    g.add_argument("--drag", type=ct.number(0.0, 100.0, unit="N per m/s"), default=None,
                   help="linear drag (N per m/s; default: the airframe's, or 1.0 with wind if it has none)")
    presets = "|".join(m.name.lower() for m in NoisePreset)
    g.add_argument("--noise", type=_noise, default=None, metavar=presets,
                   help="noise on the reported estimate (sih: a real PX4 SIH hover; default none)")
    g.add_argument("--clock-offsets", type=ct.number(0.0, 3600.0, unit="s"), default=None, metavar="S",
                   help="each vehicle's boot clock starts a seeded 0..S s before the fleet's (default 0)")
    g.add_argument("--clock-drift-ppm", type=ct.number(0.0, 1000.0, unit="ppm"), default=None, metavar="P",
                   help="each vehicle's boot clock runs a seeded -P..P ppm fast (default 0)")
    g.add_argument("--home-alt-bias", type=ct.number(0.0, 100.0, unit="m"), default=None, metavar="M",
                   help="each vehicle's origin (home) altitude is off by a seeded -M..M m (default 0)")
    g.add_argument("--failsafe-clock", type=_failsafe_clock, default=None, metavar="sim|wall",
                   help="setpoint/RC-loss timers count sim time (default; a starved fleet slows with its agents) or "
                        "wall time x speed (as real firmware)")
    g.add_argument("--px4-param-interval", type=ct.number(0.0, 10.0, unit="s"), default=None, metavar="S",
                   help="PX4 navigator refreshes its parameters at most every S s (PX4: 1; default 0: at once)")
    g.add_argument("--realism", type=_realism, default=Realism.NONE, metavar="none|px4|ardupilot",
                   help="turn on what real PX4 SIH / ArduCopter SITL showed (clock offsets and drift, home "
                        "altitude bias, --noise sih, wall-time failsafes, PX4's parameter lag); options given win")
    for flag, _, text in _LINK_OPTIONS:
        g.add_argument(flag, type=_PCT if flag.endswith(("loss", "duplicate", "reorder")) else _MS, default=0.0,
                       help=text)  # fmt: skip


def world_spec(args: argparse.Namespace) -> WorldSpec:
    link = LinkFaultSpec(**{field: getattr(args, flag[2:].replace("-", "_")) for flag, field, _ in _LINK_OPTIONS})
    given = {field: getattr(args, dest) for dest, field in _PRESET_DESTS if getattr(args, dest) is not None}
    spec = WorldSpec(wind=args.wind, gust_sigma=args.gusts, gust_tau=args.gust_tau, drag=args.drag, link=link,
                     **given)  # type: ignore[arg-type]  # fmt: skip
    return spec.with_realism(args.realism, set(given))


def world_args(w: WorldSpec) -> list[str]:
    """The options that give ``w`` (nothing for the default world)."""
    out: list[str] = []
    if w.wind != (0.0, 0.0, 0.0):
        out.append("--wind=" + ",".join(repr(float(v)) for v in w.wind))
    if w.gust_sigma:
        out += ["--gusts", repr(w.gust_sigma)]
    if w.gust_tau != WorldSpec.gust_tau:
        out += ["--gust-tau", repr(w.gust_tau)]
    if w.drag is not None:
        out += ["--drag", repr(w.drag)]
    if w.noise is not NoisePreset.NONE:
        out += ["--noise", w.noise.name.lower()]
    for flag, field, _ in _LINK_OPTIONS:
        value = getattr(w.link, field)
        if value:
            out += [flag, repr(value)]
    for flag, value in (("--clock-offsets", w.clock_offset_s), ("--clock-drift-ppm", w.clock_drift_ppm),
                        ("--home-alt-bias", w.home_alt_bias_m), ("--px4-param-interval", w.px4_param_interval_s)):
        if value:
            out += [flag, repr(value)]
    if w.failsafe_clock is not FailsafeClock.SIM:
        out += ["--failsafe-clock", w.failsafe_clock.value]
    return out
