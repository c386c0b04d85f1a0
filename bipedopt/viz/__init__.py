"""Seeing a gait: meshcat playback, a self-contained HTML page, the paper's figures.

* :func:`play` -- live meshcat viewer on localhost, several steps stitched from
  the periodic step (:func:`walk`), ground, contact markers, reaction forces;
* :func:`to_html` -- one HTML file that plays the walk with no server or network;
* :func:`plot_stick`, :func:`plot_feet`, :func:`plot_torques`,
  :func:`plot_reactions` -- the paper's Figs. 9-14 as matplotlib figures, and
  :func:`save_figures` to write them all;
* :func:`plot_sweeps`, :func:`plot_sweep` -- Fig. 8, the criterion against speed of
  speed sweeps' results; :func:`plot_limit_scales`, its companion (λ*(v), each joint's
  limit scale alone); :func:`plot_trade_off`, two actuators' limits traded at one speed;
* :func:`play_simulation`, :func:`simulation_to_html` -- a forward simulation
  (:class:`~bipedopt.simulate.Simulation`) live or as a page, the plan drawn as a ghost
  beside it; :func:`plot_tracking_error`, :func:`plot_simulation_torques` -- its figures;
* :func:`screenshot` -- render a page with headless Chromium (tests, docs).
"""

from bipedopt.viz.browser import find_chromium, screenshot
from bipedopt.viz.meshcat_player import MeshcatPlayer, SideCamera, ViewerError, play, to_html
from bipedopt.viz.plots import (
    FIGURES,
    plot_feet,
    plot_reactions,
    plot_stick,
    plot_torques,
    save_figures,
    sole_centre_of_pressure,
    stick_points,
)
from bipedopt.viz.simulation_page import (
    SimulationPlayer,
    play_simulation,
    simulation_frames,
    simulation_to_html,
)
from bipedopt.viz.simulation_plots import (
    TRACKING_TARGET,
    plot_simulation_torques,
    plot_tracking_error,
)
from bipedopt.viz.sweep_plots import plot_limit_scales, plot_sweep, plot_sweeps, plot_trade_off
from bipedopt.viz.trajectory import WalkTrajectory, walk

__all__ = [
    "FIGURES", "TRACKING_TARGET", "MeshcatPlayer", "SideCamera", "SimulationPlayer",
    "ViewerError", "WalkTrajectory", "find_chromium", "play", "play_simulation", "plot_feet",
    "plot_limit_scales", "plot_reactions", "plot_simulation_torques", "plot_stick",
    "plot_sweep", "plot_sweeps", "plot_torques", "plot_tracking_error", "plot_trade_off",
    "save_figures", "screenshot", "simulation_frames", "simulation_to_html",
    "sole_centre_of_pressure", "stick_points", "to_html", "walk",
]
