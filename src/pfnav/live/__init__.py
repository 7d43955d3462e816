"""Live streams: ``pfnav live`` (:mod:`pfnav.live.session`)."""
