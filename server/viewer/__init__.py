"""The 3D view: URDF of each exoskeleton-with-leg, the viser scene, and its WebSocket proxy."""
