"""elastocal.handeye"""
