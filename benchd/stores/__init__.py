"""The daemon's stores: one per resource, over one shared database (benchd.stores.db).

Typed rows (frozen pydantic models, the API's JSON answers): benchd.stores.rows.
"""
