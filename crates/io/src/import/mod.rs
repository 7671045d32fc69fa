//! Imports of raw captures of real devices (NMEA 0183, Teledyne RDI PD6, generic CSV).
