"""The only code that touches bytes: PointCloud2 <-> arrays, rosbag2/MCAP files."""
