"""The Data tab: choose or upload data, the robot's link and sample count, the variables to
model and the fit subset."""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

from .. import sources
from ..sources import Dataset, RobotSource
from ..uploads import BagSource, read_robot_archive
from .base import Tab

VARIABLE_LABELS = {"time": "Time", "position": "Position", "orientation": "Orientation"}
#: The frame dropdowns' choice for "any frame".
ANY_FRAME = "(any)"


class DataTab(Tab):
    title = "Data"

    def build(self, gui: Any) -> None:
        app = self.app
        choices = list(app.catalog)
        self.dataset = gui.add_dropdown(
            "Dataset", choices, initial_value=sources.default_choice(app.catalog),
            hint="Bundled robots (reachable space), pose datasets and this session's uploads")

        @self.dataset.on_update
        def _(event: Any) -> None:
            if not app.is_quiet():
                app.choose(self.dataset.value, event.client)

        self.upload = gui.add_upload_button(
            "Upload data", icon=viser.Icon.UPLOAD, mime_type="*/*",
            hint="A pose file (CSV, TUM, KITTI, NPZ), a ROS bag (.bag, .mcap, .db3, or a .zip "
                 "of a ROS 2 bag folder), a URDF, or a .zip of a robot description (URDF plus "
                 "its mesh folders)")

        @self.upload.on_upload
        def _(event: Any) -> None:
            upload = self.upload.value
            app.upload_data(upload.name, upload.content, event.client)

        self.info = gui.add_markdown("")
        with gui.add_folder("ROS bag") as self.bag_folder:
            self.topic = gui.add_dropdown("Pose topic", ["-"], initial_value="-",
                                          hint="Which of the bag's pose topics is the data")
            self.parent_frame = gui.add_dropdown(
                "Parent frame", [ANY_FRAME], initial_value=ANY_FRAME, visible=False,
                hint="For a topic carrying several frame pairs (tf): the parent frame")
            self.child_frame = gui.add_dropdown(
                "Child frame", [ANY_FRAME], initial_value=ANY_FRAME, visible=False,
                hint="For a topic carrying several frame pairs (tf): the child frame")
            for handle in (self.topic, self.parent_frame, self.child_frame):
                handle.on_update(self._on_bag_change)
            self.topics_text = gui.add_markdown("")
        self.bag_folder.visible = False
        with gui.add_folder("Robot") as self.robot_folder:
            self.urdf = gui.add_dropdown(
                "URDF in the archive", ["-"], initial_value="-", visible=False,
                hint="The uploaded archive holds several robot descriptions: which one")
            self.urdf.on_update(self._on_urdf_change)
            self.link = gui.add_dropdown("End-effector link", ["-"], initial_value="-")
            self.link.on_update(self._on_robot_change)
            self.samples = gui.add_number(
                "Robot samples", 20000, min=100, max=1_000_000, step=1000,
                hint="How many poses to sample from the robot's joint space (uniform in the "
                     "joint limits); this is the data")
            self.samples.on_update(self._on_robot_change)
            self.whole_range = gui.add_checkbox(
                "Whole joint range", False,
                hint="Sample joint vectors uniformly within the joint limits (the whole "
                     "reachable space: orientation given position is spread and multimodal); "
                     f"off: within ±{sources.TASK_SPREAD:g} rad of mid-range, a task region "
                     "where the answer is sharp")
            self.whole_range.on_update(self._on_robot_change)
            self.meshes = gui.add_markdown("")
        self.robot_folder.visible = False
        gui.add_markdown("**Variables to model**")
        self.variables = {}
        for name, label in VARIABLE_LABELS.items():
            box = gui.add_checkbox(label, name in app.state.settings.variables)
            box.on_update(self._on_variables)
            self.variables[name] = box
        settings = app.state.settings
        self.fit_samples = gui.add_number(
            "Fit samples", settings.max_fit_samples, min=100, max=2_000_000, step=1000,
            hint="EM runs on a fixed random subset of this many poses when the data is larger "
                 "(all poses are drawn and scored)")

        @self.fit_samples.on_update
        def _(event: Any) -> None:
            self._change(event, max_fit_samples=max(int(self.fit_samples.value), 1))

    # ----------------------------------------------------------- handlers
    def _change(self, event: Any, **changes: Any) -> None:
        if not self.app.is_quiet():
            self.app.fitting.change_settings(event, **changes)

    def _on_variables(self, event: Any) -> None:
        if self.app.is_quiet():
            return
        chosen = tuple(n for n, box in self.variables.items() if box.value and not box.disabled)
        if not chosen:
            self.app.notify("Choose a variable", "at least one variable must be modelled",
                            event.client)
            with self.app.quietly():
                event.target.value = True
            return
        self._change(event, variables=chosen)

    def _on_robot_change(self, event: Any) -> None:
        app = self.app
        if app.is_quiet() or app.robot is None:
            return
        old = app.robot
        spread = None if self.whole_range.value else sources.TASK_SPREAD
        src = RobotSource(old.robot, old.path, self.link.value, max(int(self.samples.value), 10),
                          spread=spread, urdfs=old.urdfs, urdf=old.urdf)
        label = self.dataset.value
        if label in app.uploads:
            app.uploads[label] = src
        app.load(lambda ctx: sources.sample_robot(src, cancelled=ctx.cancelled), label=label,
                 client=event.client)

    def _on_bag_change(self, event: Any) -> None:
        app = self.app
        data = app.data
        if app.is_quiet() or data is None or data.bag is None:
            return
        bag: BagSource = data.bag
        topic = str(self.topic.value)
        parent = None if self.parent_frame.value == ANY_FRAME else str(self.parent_frame.value)
        child = None if self.child_frame.value == ANY_FRAME else str(self.child_frame.value)
        if topic != bag.topic:
            parent = child = None  # another topic: its own frames
        chosen = bag.choose(topic, parent, child)
        label = app.choice

        def load(_ctx: Any) -> Dataset:
            new = chosen.read()
            app.uploads[label] = new
            return new
        app.load(load, label=label, client=event.client)

    def _on_urdf_change(self, event: Any) -> None:
        app = self.app
        old = app.robot
        if app.is_quiet() or old is None or not old.urdfs or self.urdf.value == old.urdf:
            return
        urdf, label = str(self.urdf.value), app.choice

        def load(ctx: Any) -> Dataset:
            src = read_robot_archive(old.path, urdf, old.samples)
            src.spread = old.spread
            ctx.check()
            app.uploads[label] = src
            return sources.sample_robot(src, cancelled=ctx.cancelled)
        app.load(load, label=label, client=event.client)

    # ------------------------------------------------------ for the app
    def on_choice(self, label: str) -> None:
        with self.app.quietly():
            options = list(self.dataset.options)
            if label not in options and label in self.app.uploads:
                self.dataset.options = options + [label]
            if label in self.dataset.options and self.dataset.value != label:
                self.dataset.value = label

    def on_data(self, data: Dataset) -> None:
        st = self.app.state
        with self.app.quietly():
            for name, box in self.variables.items():
                box.disabled = name not in data.variables
                box.value = name in st.settings.variables
        info = [f"{len(data)} poses ({data.source})"]
        if data.demo is not None:
            info.append(f"{np.unique(data.demo).size} demonstrations")
        if data.time is not None:
            info.append(f"time {float(np.min(data.time)):.3f} to {float(np.max(data.time)):.3f} s"
                        + _origin_text(data.time_origin))
        if len(data) > st.settings.max_fit_samples:
            info.append(f"fitted on a random {st.settings.max_fit_samples} of them")
        note = sources.fixed_link_note(data.robot)
        self.info.content = " · ".join(info) + ("" if note is None else f"  \n{note}")
        self._show_bag(data.bag)
        self._show_robot(data.robot)

    def _show_bag(self, bag: BagSource | None) -> None:
        self.bag_folder.visible = bag is not None
        if bag is None:
            return
        frames = bag.frames()
        parents = sorted({p for p, _ in frames})
        children = sorted({c for p, c in frames if bag.parent_frame in (None, p)})
        with self.app.quietly():
            self.topic.options = [t.topic for t in bag.topics]
            self.topic.value = bag.topic
            several = len(frames) > 1
            self.parent_frame.options = [ANY_FRAME] + parents
            self.parent_frame.value = bag.parent_frame or ANY_FRAME
            self.child_frame.options = [ANY_FRAME] + children
            self.child_frame.value = bag.child_frame or ANY_FRAME
            self.parent_frame.visible = self.child_frame.visible = several
        self.topics_text.content = "  \n".join(
            f"{'**' if t.topic == bag.topic else ''}{t.topic}"
            f"{'**' if t.topic == bag.topic else ''}: {t.msgtype.split('/')[-1]}, "
            f"{t.message_count} messages" for t in bag.topics)

    def _show_robot(self, source: RobotSource | None) -> None:
        self.robot_folder.visible = source is not None
        missing = self.app.scene.robot.show(None if source is None else source.robot)
        if source is None:
            return
        with self.app.quietly():
            self.urdf.visible = len(source.urdfs) > 1
            if source.urdfs:
                self.urdf.options = list(source.urdfs)
                self.urdf.value = source.urdf or source.urdfs[0]
            links = list(source.robot.link_names)
            self.link.options = links
            self.link.value = source.link if source.link in links else links[-1]
            self.samples.value = int(source.samples)
            self.whole_range.value = source.spread is None
        if missing:
            shown = ", ".join(f"`{m}`" for m in missing[:4])
            more = f" and {len(missing) - 4} more" if len(missing) > 4 else ""
            self.meshes.content = (
                f"**{len(missing)} mesh file(s) not found**: {shown}{more}. The robot is drawn "
                "as a skeleton; to see its meshes, zip the robot's description folder (the "
                "folder holding the URDF's folder and the mesh folders, e.g. "
                "`ur_description/`) and upload the .zip.")
        else:
            self.meshes.content = ""


def _origin_text(origin: float | None) -> str:
    if origin is None:
        return ""
    import datetime

    when = datetime.datetime.fromtimestamp(origin, tz=datetime.timezone.utc)
    return f" (t = 0 is {when:%Y-%m-%d %H:%M:%S} UTC, stamp {origin:.3f})"
