"""The unattended appliance: ``trasse daemon`` runs the logger (and optionally the online
matcher) as a service, and ``trasse status`` asks it what it is doing.

One module per job: :mod:`.config` (TOML, validated), :mod:`.service` (the supervisor),
:mod:`.retention` (cyclic deletion of older drives' files), :mod:`.triggers` (record only
while the vehicle moves or a signal is in a range), :mod:`.matching` (the matcher in its own
thread, failures isolated), :mod:`.outputs` (matched position as NMEA on a pty and as JSON
lines), :mod:`.status_server` / :mod:`.status_client` (local Unix socket), :mod:`.systemd`
(sd_notify) and :mod:`.journal` (log lines journald understands).
"""
