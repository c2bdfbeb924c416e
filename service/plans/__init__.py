"""What a run is asked to do: the station file, motion profiles, the plan check, part limits."""
