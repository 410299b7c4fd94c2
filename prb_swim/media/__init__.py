"""Layer 4, media: figures, offscreen video and marker tracking, all from recorded results.

* :mod:`~prb_swim.media.figures`: the one figure saver (:func:`save_figure`; matplotlib on Agg);
* :mod:`~prb_swim.media.plot`: result plots (runs, fits, sweeps, wrenches, paths);
* :mod:`~prb_swim.media.camera`: the offscreen GL context, camera presets and the projection to pixels;
* :mod:`~prb_swim.media.markers`: marker spheres on a model, measured markers to draw;
* :mod:`~prb_swim.media.replay`: the motion a video replays (trajectory, run CSV, or a spec through the
  systems registry);
* :mod:`~prb_swim.media.render`: the video (:func:`render_video`, :func:`render_spec`);
* :mod:`~prb_swim.media.track`: coloured-marker tracking into the traces the fitters read;
* :mod:`~prb_swim.media.blobs`: marker candidates from a colour mask (split or partly hidden markers
  grouped, sub-pixel centres);
* :mod:`~prb_swim.media.calibration`: pixels to metres (scale, homography, camera matrix).

Media may import every layer below it (core, engine, fitting, systems), never scale or cli.
"""
from prb_swim.media.calibration import (Calibration, dlt_calibration, homography_calibration, read_calibration,
                                        scale_calibration, triangulate)
from prb_swim.media.camera import (PRESETS, CameraRig, RenderError, auto_camera, backend, camera_rig,
                                   frame_camera, make_renderer, project)
from prb_swim.media.figures import plt, save_figure
from prb_swim.media.markers import MeasuredMarkers, add_marker_geoms, marker_geom_ids, measured_markers, register_trace
from prb_swim.media.plot import (HeatmapGrid, draw_trajectory, fit_overlay, heatmap_grid, plot_run, read_sweep_csv,
                                 speed_vs_parameter, sweep_heatmap, sweep_plot, trajectory_plane, wrench_timeseries)
from prb_swim.media.render import OVERLAYS, RenderStats, render_spec, render_video
from prb_swim.media.replay import Motion, as_motion, frame_times, motion_from_run, motion_of_spec, qpos_at, vehicle_motion
from prb_swim.media.track import (ColorRange, TrackResult, associate, body_order, detect, marker_positions_3d,
                                  parse_color, track_video, write_deflection_trace, write_marker_file)

__all__ = [
    # figures and plots
    "plt", "save_figure", "plot_run", "fit_overlay", "speed_vs_parameter", "read_sweep_csv", "HeatmapGrid",
    "heatmap_grid", "sweep_heatmap", "sweep_plot", "wrench_timeseries", "draw_trajectory", "trajectory_plane",
    # video
    "PRESETS", "OVERLAYS", "CameraRig", "RenderError", "auto_camera", "backend", "camera_rig", "frame_camera",
    "make_renderer", "project", "MeasuredMarkers", "add_marker_geoms", "marker_geom_ids", "measured_markers",
    "register_trace", "Motion", "as_motion", "frame_times", "motion_from_run", "motion_of_spec", "qpos_at",
    "vehicle_motion", "RenderStats", "render_spec", "render_video",
    # tracking and calibration
    "ColorRange", "TrackResult", "associate", "body_order", "detect", "marker_positions_3d", "parse_color",
    "track_video", "write_deflection_trace", "write_marker_file", "Calibration", "dlt_calibration",
    "homography_calibration", "read_calibration", "scale_calibration", "triangulate",
]
