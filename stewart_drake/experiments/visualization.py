"""Meshcat: the platform drawn live, and runs saved as self-contained HTML replays.

Drake's ``MeshcatVisualizer`` draws the model's illustration geometry (docs/paper.md, "The
simulated plant"; ``models/stewart_platform.sdf``) from the SceneGraph. A replay is Meshcat's own
animation recording, published into the scene and exported by ``Meshcat.StaticHtml()``: one HTML
file with the three.js viewer inlined, which opens in a browser with no server and no network
(about 2.2 MB of viewer plus about 90 kB per simulated second at 33 frames/s).

Typical use::

    meshcat = start_meshcat()                       # loopback only, URL printed
    loop = build_closed_loop(scenario, meshcat=meshcat)  # adds the visualizer and frames it
    start_recording(loop.visualizer)
    ...simulate...
    html = finish_recording(loop.visualizer, meshcat)
"""

import numpy as np
from pydrake.geometry import (
    Meshcat,
    MeshcatParams,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Role,
)
from pydrake.systems.framework import DiagramBuilder

from stewart_drake.framework.sampled import SAMPLE_PERIOD
from stewart_drake.hardware.plant import add_stewart_platform

#: Frames per second of the visualizer, hence of a replay's animation: one frame every 10
#: samples of 3 ms (30 ms, 33.3 frames/s), so that the visualizer's publish events fall on
#: the 3 ms grid and therefore on the integrator's (docs/integration.md: an event between
#: two steps cuts them short). Ten samples, not eleven: Drake numbers a recording's frames
#: floor(t * fps), and k * 0.033 s * (1 / 0.033 s) falls just below k for one k in eight
#: (a frame overwritten by the next pose), k * 0.030 s * (1 / 0.030 s) for none in the
#: first 20,000. About 33 frames/s keeps a 5 s run's HTML near 2.8 MB and still moves
#: smoothly at the paper's 0.5-1 Hz commands.
REPLAY_FPS = 1.0 / (10 * SAMPLE_PERIOD)

#: Default camera (m, Drake's z-up world): front-right of the platform and above it,
#: looking at the middle of the legs. The platform is about 0.5 m tall, 0.56 m across.
CAMERA_POSITION = (0.62, -0.72, 0.52)
CAMERA_TARGET = (0.0, 0.0, 0.2)


def start_meshcat(port: int | None = None, verbose: bool = True) -> Meshcat:
    """A Meshcat server listening on loopback only (``localhost``; Drake's default
    listens on every interface), the camera framed on the platform, its URL printed.
    ``port``: None takes the first free port from 7000 on."""
    params = MeshcatParams(host="localhost")
    if port is not None:
        params.port = port
    meshcat = Meshcat(params)
    frame_platform(meshcat)
    if verbose:
        print(f"Meshcat: {meshcat.web_url()}")
    return meshcat


def frame_platform(meshcat: Meshcat, camera=CAMERA_POSITION, target=CAMERA_TARGET) -> None:
    """Put the default camera at ``camera`` looking at ``target`` (world frame, m)."""
    meshcat.SetCameraPose(np.asarray(camera, dtype=float), np.asarray(target, dtype=float))


def add_visualizer(
    builder, source, meshcat: Meshcat, fps: float = REPLAY_FPS
) -> MeshcatVisualizer:
    """Add a ``MeshcatVisualizer`` of the illustration geometry, publishing ``fps`` times
    per simulated second (which is also the frame rate of a recording), and frame the
    camera on the platform. ``source``: the SceneGraph in ``builder``, or a query-object
    output port (e.g. the rig's ``query_object``)."""
    params = MeshcatVisualizerParams(role=Role.kIllustration, publish_period=1.0 / fps)
    if hasattr(source, "get_query_output_port"):
        source = source.get_query_output_port()
    visualizer = MeshcatVisualizer.AddToBuilder(builder, source, meshcat, params)
    frame_platform(meshcat)
    return visualizer


def start_recording(visualizer: MeshcatVisualizer, live: bool = False) -> None:
    """Record every publish of ``visualizer`` as an animation frame (at its simulated
    time). ``live``: also move the scene in open browsers while recording (slower)."""
    visualizer.StartRecording(set_transforms_while_recording=live)


def finish_recording(visualizer: MeshcatVisualizer, meshcat: Meshcat) -> str:
    """Stop the recording, publish it into the scene and return the scene as one
    self-contained HTML page (``Meshcat.StaticHtml()``) that plays it back."""
    visualizer.StopRecording()
    visualizer.PublishRecording()
    return meshcat.StaticHtml()


def html_replay_of_poses(
    times,
    poses,
    geometry=None,
    plant_config=None,
    fps: float = REPLAY_FPS,
    meshcat: Meshcat | None = None,
) -> str:
    """A replay drawn from a finished run's logged plate poses (``logs["time"]``,
    ``logs["pose"]``, e.g. from a saved ``logs.npz``), without simulating again.

    Each frame puts the plate at the logged pose and closes every leg exactly on it
    (``StewartPlatform.set_task_state``); the legs of a bushing plant differ from the
    simulated ones only by the bushing stretch (micrometres)."""
    times = np.asarray(times, dtype=float)
    poses = np.asarray(poses, dtype=float)
    if meshcat is None:
        meshcat = start_meshcat(verbose=False)
    builder = DiagramBuilder()
    platform = add_stewart_platform(builder, geometry, plant_config)
    visualizer = add_visualizer(builder, platform.scene_graph, meshcat, fps)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = platform.plant.GetMyMutableContextFromRoot(context)
    viz_context = visualizer.GetMyContextFromRoot(context)
    start_recording(visualizer)
    for t in np.arange(times[0], times[-1] + 0.5 / fps, 1.0 / fps):
        k = min(int(np.searchsorted(times, t)), len(times) - 1)
        context.SetTime(float(t))
        platform.set_task_state(plant_context, poses[k])
        visualizer.ForcedPublish(viz_context)
    return finish_recording(visualizer, meshcat)
