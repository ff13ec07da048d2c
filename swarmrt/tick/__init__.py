"""The tick protocol: the plant's side (:mod:`swarmrt.tick.plant`) and a robot's
(:mod:`swarmrt.tick.robot`), on any :class:`swarmrt.bus.Bus`."""
