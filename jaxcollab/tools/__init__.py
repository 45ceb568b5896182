"""Tools around the controller: the interactive viewer, videos, mounting any MJCF arm."""
