"""File formats: CSV loop data here; MCAP recordings in clid_ros.bag."""
