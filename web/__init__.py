"""The technician dashboard's static files (HTML, ES modules, CSS): package data."""
