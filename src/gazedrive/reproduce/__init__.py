"""`gazedrive reproduce`: the whole paper pipeline, stage by stage, resumable."""
