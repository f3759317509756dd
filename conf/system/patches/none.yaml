# No patches: the bare aluminium beam (no piezoceramics, no circuit). Only the open
# loop can be built without patches: python -m pipeline system/patches=none system.loop=open
{}
