"""The REST service (FastAPI): ``create_app(Settings())``; see API.md for the contract."""
