Header header

# The path to the node in the server
string path

# The children of the node
string[] children
string[] internal_outcomes
string[] outcomes_from
string[] outcomes_to
string[] container_outcomes
