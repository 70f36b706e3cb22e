"""The live view's control panel (viser GUI): which run (listed by name and arrival time), play /
pause / restart, speed, "show newest run", the satellite group, the camera (frame the flight, follow
the quadrotor), and an expanded legend. The panel is docked in its own column on the right, so it
covers nothing of the scene, which puts the satellite group on the lab's left.
"""
from __future__ import annotations

import threading
import time
from typing import Any

from server.live_view.playback import NO_RUN, SPEED_MAX, SPEED_MIN, Frame

STATUS_PERIOD_S = 0.2              # status text re-sent at most this often while playing
PANEL_WIDTH_PX = 320

LEGEND = ("Blue: reference · orange: flown trail · grey box: flight volume · "
          "red rotor: rotor 1 (+x, front) · axes: red x, green y, blue z (body).  \n"
          "Satellite group (left of the lab): purple = satellite's own LVLH track, orange = quadrotor "
          "track mapped back (both × λ_L). Rotors are drawn at 1/25 of their speed.  \n"
          "A formation: one quadrotor per satellite (labelled member 1, 2, …), each with its own trail "
          "colour (member 1 orange, 2 green, 3 cyan, 4 magenta) and its reference, and every satellite on its "
          "track in the one LVLH frame around the target.")


class Panel:
    """The GUI handles (in the shared ``handles`` dict) and their callbacks into ``view``.

    Parameters
    ----------
    server : viser.ViserServer
    handles : dict
    view : LiveView
        Gives ``play``, ``pause``, ``restart``, ``set_speed``, ``select``, ``set_follow_newest``,
        ``set_show_satellite``, ``set_follow_vehicle``, ``frame_flight``, ``run_for_label`` and
        ``selected_run_id``.
    """

    def __init__(self, server: Any, handles: dict[str, Any], view: Any) -> None:
        self.server = server
        self.h = handles
        self.view = view
        self.last_options: tuple[str, ...] = ()
        self.last_status = ""
        self.last_state = ""
        self.status_sent_at = 0.0
        # Set while the renderer itself writes GUI values, so that its writes (which viser turns
        # into synchronous update callbacks) are not taken for the user's choices.
        self.writing = threading.local()

    def build(self) -> None:
        gui = self.server.gui
        h = self.h
        # Docked, the panel takes its own column: the scene (satellite group included) is never under it.
        gui.configure_theme(show_share_button=False)
        gui.main_panel.dock_right()
        gui.main_panel.set_width(PANEL_WIDTH_PX)
        with gui.add_folder("Playback"):
            h["status"] = gui.add_markdown("**No run yet.**")
            h["run"] = gui.add_dropdown("Run", (NO_RUN,), hint="Which run to show (name and arrival time)")
            h["play"] = gui.add_button("Play", hint="Play the selected run")
            h["pause"] = gui.add_button("Pause", hint="Hold the current time")
            h["restart"] = gui.add_button("Restart", hint="Back to t = 0 and play")
            h["speed"] = gui.add_slider("Speed (× real time)", min=SPEED_MIN, max=SPEED_MAX, step=0.25,
                                        initial_value=1.0, marks=((0.25, "¼"), (1.0, "1"), (5.0, "5"), (10.0, "10")))
            h["follow"] = gui.add_checkbox("Show newest run", True, hint="Select each new run as it arrives")
            h["show_satellite"] = gui.add_checkbox("Satellite group", True,
                                                   hint="Show the satellite in its LVLH frame (emulation runs)")
        with gui.add_folder("Camera"):
            h["frame"] = gui.add_button("Frame the flight", hint="Look at the flight volume and the quadrotor")
            h["follow_vehicle"] = gui.add_checkbox("Follow the quadrotor", False,
                                                   hint="Keep the camera aimed at the quadrotor while it flies")
        with gui.add_folder("Legend", expand_by_default=True):
            h["legend"] = gui.add_markdown(LEGEND)

        view = self.view
        h["play"].on_click(lambda _event: view.play())
        h["pause"].on_click(lambda _event: view.pause())
        h["restart"].on_click(lambda _event: view.restart())
        h["frame"].on_click(lambda _event: view.frame_flight())
        h["speed"].on_update(lambda event: None if self.renderer_writing else view.set_speed(float(event.target.value)))

        def on_run(event: Any) -> None:
            if self.renderer_writing:
                return
            run_id = view.run_for_label(event.target.value)
            if run_id is not None and run_id != view.selected_run_id:
                view.select(run_id)
                view.play()

        h["run"].on_update(on_run)
        h["follow"].on_update(lambda event: view.set_follow_newest(bool(event.target.value)))
        h["show_satellite"].on_update(lambda event: view.set_show_satellite(bool(event.target.value)))
        h["follow_vehicle"].on_update(lambda event: view.set_follow_vehicle(bool(event.target.value)))

    @property
    def renderer_writing(self) -> bool:
        return getattr(self.writing, "active", False)

    def update(self, frame: Frame, now: float | None = None) -> None:
        """Run list, selection, speed and status for ``frame`` (status throttled while playing)."""
        h = self.h
        now = time.monotonic() if now is None else now
        self.writing.active = True
        try:
            if frame.options != self.last_options:
                h["run"].options = frame.options
                self.last_options = frame.options
            if h["run"].value != frame.selected_label and frame.selected_label in frame.options:
                h["run"].value = frame.selected_label
            if abs(h["speed"].value - frame.speed) > 1e-9:
                h["speed"].value = frame.speed
            if frame.status != self.last_status and (
                    frame.state != self.last_state or now - self.status_sent_at >= STATUS_PERIOD_S):
                h["status"].content = frame.status
                self.last_status = frame.status
                self.last_state = frame.state
                self.status_sent_at = now
        finally:
            self.writing.active = False
