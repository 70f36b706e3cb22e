"""Live 3D view of quadrotor runs in viser, on its own port (docs/DESIGN.md §15, §17).

:class:`LiveView` keeps the runs it was given (:meth:`LiveView.publish` for a finished
:class:`~sim_core.simulate.RunResult`, :meth:`LiveView.stream` for a run fed in chunks while it
computes) and plays one of them back in a viser scene:

* ``/lab``: the flight volume (wireframe box), a floor grid, the reference trajectory (blue),
  the flown trail (orange) and the quadrotor ``/lab/quad`` (body axes, two arms, four rotors
  that turn in their own directions at a speed proportional to their rotor speed);
* ``/satellite``: for satellite emulations (``reference.type == "satellite"``), the target's
  LVLH frame beside the lab (on its −x side, clear of the control panel), the satellite's own
  track and the satellite body holding its attitude, plus the quadrotor's track mapped back to
  LVLH (drawn at the lab's length scale so both groups have the same size on screen);
* a formation (:meth:`LiveView.publish_formation`, or runs published with labels
  ``"<name>/member i"``) is one entry of the run list: one quadrotor per member (labelled
  ``member i``, ``/lab/quad`` the first, ``/lab/member<i>/quad`` the others), each with its trail
  (in ``MEMBER_TRAIL_COLORS``: the first orange as a single run's, the others their own) and reference, and every member's satellite on its track in the one LVLH frame (the formation
  shares one similarity map, so one target at the LVLH origin).

Every client's camera starts framed on the flight volume and the quadrotor; the panel can frame it
again or keep following the quadrotor. GUI (viser's panel, collapsible): which run to show (by name
and arrival time), play / pause / restart, playback speed 0.25×–10× real time, show the newest run
automatically, show the satellite group, the camera, the legend.

The package's parts: :mod:`~server.live_view.scene` (what is drawn and from what),
:mod:`~server.live_view.playback` (runs kept, playback state, frames), :mod:`~server.live_view.gui`
(the panel) and :mod:`~server.live_view.view` (:class:`LiveView`, the thread that draws).
"""
from server.live_view.gui import LEGEND, STATUS_PERIOD_S
from server.live_view.playback import (MAX_SAMPLE_RATE_HZ, MAX_SAMPLES_PER_RUN, NO_RUN, ROTOR_VISUAL_FRACTION,
                                       SPEED_MAX, SPEED_MIN, Frame, Playback, Track)
from server.live_view.scene import (MAPPED_BACK_COLOR, MEMBER_TRAIL_COLORS, REFERENCE_COLOR, ROTOR_DIRECTIONS, ROTOR_LAYOUT,
                                    SATELLITE_TRACK_COLOR, TRAIL_COLOR, TRAIL_SEGMENTS, SatelliteTrack, Scene,
                                    camera_pose, flight_volume, rotor_layout, satellite_track)
from server.live_view.view import TRAIL_PERIOD_S, LiveView

__all__ = [
    "LEGEND", "MAPPED_BACK_COLOR", "MEMBER_TRAIL_COLORS", "MAX_SAMPLE_RATE_HZ", "MAX_SAMPLES_PER_RUN", "NO_RUN", "REFERENCE_COLOR",
    "ROTOR_DIRECTIONS", "ROTOR_LAYOUT", "ROTOR_VISUAL_FRACTION", "SATELLITE_TRACK_COLOR", "SPEED_MAX", "SPEED_MIN",
    "STATUS_PERIOD_S", "TRAIL_COLOR", "TRAIL_PERIOD_S", "TRAIL_SEGMENTS", "Frame", "LiveView", "Playback",
    "SatelliteTrack", "Scene", "Track", "camera_pose", "flight_volume", "rotor_layout", "satellite_track",
]
