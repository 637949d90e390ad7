"""The ``sitl`` options of the world (docs/world.md): parsing into a WorldSpec and back into arguments."""

from __future__ import annotations

import argparse

from flycam_sitl.adapters.config.world import NoisePreset, WorldSpec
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
    g.add_argument("--noise", type=_noise, default=NoisePreset.NONE, metavar=presets,
                   help="noise on the reported estimate (sih: a real PX4 SIH hover)")
    for flag, _, text in _LINK_OPTIONS:
        g.add_argument(flag, type=_PCT if flag.endswith(("loss", "duplicate", "reorder")) else _MS, default=0.0,
                       help=text)  # fmt: skip


def world_spec(args: argparse.Namespace) -> WorldSpec:
    link = LinkFaultSpec(**{field: getattr(args, flag[2:].replace("-", "_")) for flag, field, _ in _LINK_OPTIONS})
    return WorldSpec(wind=args.wind, gust_sigma=args.gusts, gust_tau=args.gust_tau, drag=args.drag,
                     noise=args.noise, link=link)  # fmt: skip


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
    return out
