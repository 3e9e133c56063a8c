"""Figures (matplotlib, no pyplot state): functions return :class:`matplotlib.figure.Figure`;
callers save them (``fig.savefig(path)``)."""

from cobl.viz.plots import plot_episode, plot_scene, plot_trajectories, save_figure

__all__ = ["plot_episode", "plot_scene", "plot_trajectories", "save_figure"]
