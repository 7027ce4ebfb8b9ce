"""What the routers do, without HTTP: session configurations, running sessions, recordings
and their exports, custom routines, the routine preview and the demo data."""
