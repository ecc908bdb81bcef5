"""Figures: a run's drum cross-section and time series, a sweep's regime map, beds and
streak probability. Importing this package does not choose a matplotlib backend.

plot_bed          the drum cross-section: bed composition, free surface, wall (Figs. 9/13)
plot_series       the layer midpoint's flux, velocities, thickness (and segment angles)
plot_regime       regime map of a sweep over two axes (and a facet)
plot_beds         final beds of a sweep on a grid over one or two axes
plot_probability  streak probability over an ensemble axis of a sweep
"""

from .run import BED_CMAP, OKABE_ITO, bed_legend_handles, plot_bed, plot_series, surface_line
from .sweep import plot_beds, plot_probability, plot_regime

__all__ = ["BED_CMAP", "OKABE_ITO", "bed_legend_handles", "plot_bed", "plot_beds",
           "plot_probability", "plot_regime", "plot_series", "surface_line"]
