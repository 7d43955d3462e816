"""Raw GNSS measurements: what a receiver measured per satellite, and the broadcast
ephemerides that place the satellites.

:mod:`pfnav.gnss.observations` reads pseudoranges, Dopplers and C/N0 per satellite and signal
(u-blox RXM-RAWX, RINEX 3 observation files); :mod:`pfnav.gnss.ephemeris` decodes the
navigation messages a u-blox log carries (RXM-SFRBX: GPS LNAV and CNAV, Galileo I/NAV) or
reads a RINEX navigation file. The GNSS side is cssrlib's (MIT; its RINEX reader, its
navigation-message decoders, its orbit and clock models), chosen for measuring best among
the Python libraries (#24: its satellite positions agree with RTKLIB's to 5 µm for GPS and
7 cm for Galileo; gnss-lib-py fetches ephemerides over the network and has no Galileo clocks
here, georinex's Kepler solution was 1.4 km off): pfnav adds the u-blox framing, the
checks a navigation message must pass, and arrays the filters can take.
"""

from __future__ import annotations

from pfnav.io.tables import InputError

CSSRLIB_HINT = "pip install --no-deps cssrlib==1.2.1 bitstruct==8.24.0 (make does this)"


def require_cssrlib() -> None:
    """Raise one clear line when cssrlib, which the raw GNSS side needs, is not installed."""
    try:
        import cssrlib  # noqa: F401
    except ImportError:
        raise InputError(f"raw GNSS measurements need cssrlib: {CSSRLIB_HINT}") from None


def read_ubx_raw(path):
    """A u-blox log's raw observations (RXM-RAWX) and broadcast ephemerides (RXM-SFRBX),
    in one pass over the log: ``(RawObservations, Ephemerides)``."""
    from pathlib import Path

    from pfnav.gnss.ephemeris import NavigationDecoder
    from pfnav.gnss.observations import RawxCollector
    from pfnav.io.ubx import _ubx_messages

    p = Path(path)
    obs = RawxCollector(str(p))
    nav = NavigationDecoder(str(p))
    for n, msg in _ubx_messages(p, obs.skips):
        obs.feed(n, msg)
        nav.feed(msg)
    return obs.result(), nav.result()
