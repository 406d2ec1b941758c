"""(see its issue)"""
