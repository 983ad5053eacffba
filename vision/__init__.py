"""elastocal.vision"""
