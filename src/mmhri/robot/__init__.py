"""The simulated robot: the delivery task (its body is `mmhri.embodiment`), closed-loop trials."""
