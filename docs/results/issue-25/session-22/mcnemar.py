import json,math,sys
def load(p): return {e['seed']:e['success'] for e in json.load(open(p))['episodes']}
def mc(a,b):
    s=sum(1 for k in a if a[k] and not b[k]); r=sum(1 for k in a if b[k] and not a[k]); n=s+r
    p=min(1,2*sum(math.comb(n,i) for i in range(0,min(s,r)+1))/2**n) if n else 1
    both=sum(1 for k in a if a[k] and b[k])
    return both,s,r,p
for x,y in zip(sys.argv[1::2],sys.argv[2::2]):
    print(x,'vs',y,'both/first only/second only/p =',mc(load(x),load(y)))
