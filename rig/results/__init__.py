"""A lab's results store: every `rig test` run as rows of a database (SQLite on one
station, PostgreSQL for a lab), the queries of `rig results` and their figures.

record_in: a run's folder read as hostile input, and its rows; tables: the schema and its
upgrades; store: the one interface over both engines; stats: yield and capability; plots:
the trend's figure.
"""
