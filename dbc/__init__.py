"""The project's own DBC files (the bench car), shipped as package data so an installed trasse
finds them where a checkout has them: ``dbc/`` beside ``vehicle/``."""
