"""Readers that turn bags and datasets into :class:`~twinslam.frontend.types.Recording`s.

Only this package imports rosbags (readers and the recording writer), and
``twinslam.compare.export`` for the result bag, which it builds from this package's message
builders and atomic writer.
"""
