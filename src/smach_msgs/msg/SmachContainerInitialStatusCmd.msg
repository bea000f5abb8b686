# The path to the node in the server
string path

# The desired initial state(s)
string[] initial_states

# Initial userdata
string local_data
