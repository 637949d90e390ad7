"""Pictures of a flight: trajectories.png and flight.gif/.mp4, after ``fly`` or by ``flycam-sitl replay``."""
