"""Foxglove: a run's world as a 3-D scene, recorded (scene.mcap) and served live.

- `scene`: a world state as Foxglove messages (pure: numpy and foxglove-sdk's types);
- `sink`: those messages to an MCAP file and/or the live WebSocket server (`--live`);
- `feed`: `zuav sim`'s world ticks as scene states (the supervisor's are
  `zuav.nodes.scene_feed`'s).
"""
