"""Sessions: the store (SQLite), the recorder (a hub subscriber), replay (into the same hub),
export (CSV, MCAP), video tracks (Tracker CSV) and the comparison of model and measurement."""
