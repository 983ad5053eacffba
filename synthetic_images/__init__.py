"""elastocal.synthetic_images"""
