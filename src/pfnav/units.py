"""Units pfnav converts from at its edges (everything inside is SI)."""

G0 = 9.80665  # standard gravity, m/s² per g (the unit of an accelerometer logged in g)
