"""Navigation: the Earth model, frames, the strapdown mechanization, alignment (mount,
clock, platform) and the along-track reduction of a 3-D log."""
