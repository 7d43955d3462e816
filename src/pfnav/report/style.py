"""The report's colours, one set for the interactive page (:mod:`pfnav.report.html`) and the
static figures (:mod:`pfnav.report.figures3d`), so that a plot reads the same in both."""

COLORS = {
    "fixes": "#7f7f7f",
    "withheld": "#d62728",
    "outside": "#bcbcbc",
    "fused": "#1f77b4",
    "smoothed": "#2ca02c",
    "outage": "#ff7f0e",
    "sigma": "rgba(31, 119, 180, 0.18)",
}
# the sensor axes x, y, z (forward, right, down), or the 1-D model's b and S
AXIS_COLORS = ("#1f77b4", "#d62728", "#2ca02c")
