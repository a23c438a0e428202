"""Skybrush `.skyc` shows in and out: an edge beside emit/, mavlink/ and mcaplog/.

A `.skyc` is a ZIP holding `show.json` (format version 1): the swarm's drones, each with its
home, a trajectory of timed Bézier segments and a light program as bytecode, in the show's
NWU frame (x north, y west, z up), optionally placed on the Earth by `environment.location`
(an origin and the bearing of +x). `showc.skyc.lights` reads and writes the bytecode,
`showc.skyc.bezier` the curves, `showc.skyc.file` the archive, `showc.skyc.convert` turns a
showc plan into a `.skyc` and a `.skyc` into a plan the verifier can check.
"""
