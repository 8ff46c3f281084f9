"""Robot-agnostic rosbag2 MCAP tools: record, play, info, reindex (kamanbare-bag), without rosbag2."""
