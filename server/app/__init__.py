"""The console's FastAPI server: :func:`server.app.main.create_app` builds it from Settings."""
