# handlift_io: CSV and JSON readers/writers.
handlift_add_test(io_csv_test SOURCES csv_test.cc LIBS handlift_io)
handlift_add_test(io_json_test SOURCES json_test.cc LIBS handlift_io)
