"""bblab: the ball-and-beam control lab."""
