# Placeholder: the container deployment is described in the deployment section
# of the README once the services exist.
services: {}
