"""The compiled-show contract between the compiler and its edges.

`show.py`: `CompiledShow`, the typed view of OUT/ (show.json, report.json, the drone CSVs),
and `read_compiled`. `mission.py`: the mission model, the MAVLink enums it uses and the mission
files (.waypoints, .plan, .setpoints.csv). `emit/` writes these; `mavlink/`, `mcaplog/` and
`commands/` read them and import nothing from `emit/`.
"""
