"""pytest plugin for mavsitl scenarios (being built for issue 7)."""
