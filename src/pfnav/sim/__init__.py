"""Simulators: the paper's along-track drive (``drive1d``), the 3-D drive and walk
(``drive3d``), and the sensor grades and trajectories of the 3-D one (``grades``)."""

# the files ``pfnav simulate`` writes, of the along-track drive and of the 3-D one: a
# simulation into a folder removes those an earlier one of the other kind left there
DRIVE_1D_FILES = ("imu.csv", "gnss.csv", "truth.csv")
DRIVE_3D_FILES = ("imu.csv", "gnss.pos", "truth.pos", "config.toml")
RAW_3D_FILES = ("gnss.obs",)  # with --raw-nav: the raw measurements (RINEX 3)
SIMULATE_FAMILY = (
    "imu.csv", "gnss.csv", "truth.csv", "gnss.pos", "truth.pos", "config.toml", "gnss.obs",
)  # fmt: skip
