"""The operator's station in a browser (`rig station`): a web server of its own process
that shows each bench's daemon, runs the station's plans and reads the results store.
Needs the `station` extra (Starlette, uvicorn, argon2-cffi)."""

# who may do what, each with the rights of those before it (rig.station.users.may); here,
# where `rig`'s parser reads them without importing the station
ROLES = ("viewer", "operator", "engineer")
