"""The hardware-in-the-loop messages (docs/hardware_in_the_loop.md): ``status_t`` (the rig
to the controller, every 3 ms sample) and ``command_t`` (the controller to the rig, one per
status), defined by the ``.lcm`` files of this folder. ``stewart_lcm/`` is what LCM's
``lcm-gen`` makes of them; after changing a definition, regenerate it with::

    lcm-gen --python --ppath stewart_drake/experiments/messages \
        stewart_drake/experiments/messages/*.lcm
"""

from stewart_drake.experiments.messages.stewart_lcm import command_t, status_t

__all__ = ["command_t", "status_t"]
