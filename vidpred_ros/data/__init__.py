"""The converters: recorded bags and the paper's TFRecords into training shards, and the shards read back."""
