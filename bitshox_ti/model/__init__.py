"""What a car and its world are, as data: spec (CarSpec and its validation), presets/, surfaces, terrain (heightfields)."""
