# Writes into the database (topic tms_db_data).
Header header
tms_msg_db/Tmsdb[] tmsdb
