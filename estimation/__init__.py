"""Wind estimation from a boat's telemetry: filterpy UKFs with and without a masthead wind
sensor (``ukf``), simulated sensors (``sensors``), the scenarios they are scored on
(``scenarios``), the evaluation against the simulator's truth (``evaluate``), and live use on
a MAVLink link (``live``). See docs/estimation.md."""
