"""The operator's station in a browser (`rig station`): a web server of its own process
that shows each bench's daemon, runs the station's plans and reads the results store.
Needs the `station` extra (Starlette, uvicorn, argon2-cffi)."""
