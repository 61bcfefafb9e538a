"""fts-station: the web ground station (docs/station.md)."""
