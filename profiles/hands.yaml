extends: robust
description: >-
  robust with fingertip recognition: follows one fingertip of a hand (open, palm to the camera, or pointing) 0.5-1 m
  away, or nothing (heads, shoulders, furniture and walls are never targets); a new tip is followed after 0.1 s.
perception:
  # fingertips by their 3-D shape (follow/perception/fingertips.py); the gate around the predicted tip is wide enough
  # for 2-3 m/s waves (a hand's own acceleration puts it up to ~35 mm off the prediction at the turns)
  tracking: {fingertips: true, gate_radius_m: 0.05, acquire_s: 0.1, lost_s: 0.1}
