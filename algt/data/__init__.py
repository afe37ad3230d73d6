"""Data: the synthetic aerial dataset, UrbanLaneGraph preparation, the sample format and readers."""
