"""The three map classes every grid of the product uses (ground truth, observations, predictions)."""

UNKNOWN, OCCUPIED, FREE = 0, 1, 2
